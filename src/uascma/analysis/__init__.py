"""Analyses over many models: how robust the paper's findings are to the numbers it left open."""
