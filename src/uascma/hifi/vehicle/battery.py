"""LiPo battery: packs of Thevenin cells in parallel, cut-off voltage, end-of-discharge prediction.

Cell model (equivalent circuit, Chen & Rincon-Mora 2006, IEEE Trans. Energy Conversion 21(2),
"Accurate electrical battery model capable of predicting runtime and I-V performance", fitted on
a Li-ion polymer cell): open-circuit voltage
OCV(s) = -a e^(-b s) + c + d s - e s^2 + f s^3, series resistance R0(s) = r0a e^(-r0b s) + r0c,
one RC pair (R1, C1) for the polarisation, state of charge s = s0 - q / Q. The structure follows
the role of NASA ProgPy's BatteryCircuit (states: charge and capacitor voltages; input: load;
event: EOD when the terminal voltage reaches cut-off), re-implemented here for a fast hot loop.

Pack arrangement (series-parallel, after Sharma & Atkins 2021): each pack is ``cells_in_series``
cells in series; the packs are connected in parallel and share the terminal voltage.

Degradation hook (docs/faults.md): :meth:`Battery.apply_fade` scales capacity (capacity fade) and
resistances (power fade) of each pack.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from uascma.hifi.vehicle import kernels as K

# Chen & Rincon-Mora (2006), 850 mAh Li-polymer cell: OCV coefficients (V), and the shape of the
# series resistance R0(s) = 0.1562 e^(-24.37 s) + 0.07446 ohm (the magnitude is set per pack: a
# high-rate drone LiPo has a fraction of that cell's resistance).
CHEN_OCV = (1.031, 35.0, 3.685, 0.2156, 0.1178, 0.3201)
CHEN_R0 = (0.1562, 24.37, 0.07446)


@dataclass(frozen=True)
class PackParams:
    """One pack of identical cells in series.

    ``cell_capacity_ah`` (A h); ``cell_r0_ohm`` series resistance of a cell at high state of
    charge, with the low-SoC rise of the reference cell: R0(s) = r0 (1 + 2.098 e^(-24.37 s));
    ``cell_r1_ohm`` and ``cell_rc_time_constant_s`` the polarisation RC pair;
    ``cutoff_v_per_cell`` (V); ``soc_initial`` in [0, 1]; ``capacity_scale`` and
    ``resistance_scale`` are the fade factors (1 = healthy).
    """

    cells_in_series: int
    cell_capacity_ah: float
    cell_r0_ohm: float
    cell_r1_ohm: float
    cell_rc_time_constant_s: float
    cutoff_v_per_cell: float
    soc_initial: float
    capacity_scale: float = 1.0  # 1: no fade (a flight's fades: [battery.fade] of hifi.toml)
    resistance_scale: float = 1.0

    def row(self) -> np.ndarray:
        """The kernel parameter row (layout ``kernels.BP_*``)."""
        rs = self.resistance_scale
        r = np.zeros(K.BP_LEN)
        r[K.BP_NS] = self.cells_in_series
        r[K.BP_Q] = self.cell_capacity_ah * 3600.0 * self.capacity_scale
        r[K.BP_SOC0] = self.soc_initial
        r[K.BP_R0A] = self.cell_r0_ohm * rs * CHEN_R0[0] / CHEN_R0[2]
        r[K.BP_R0B] = CHEN_R0[1]
        r[K.BP_R0C] = self.cell_r0_ohm * rs
        r[K.BP_R1] = self.cell_r1_ohm * rs
        r[K.BP_C1] = self.cell_rc_time_constant_s / self.cell_r1_ohm * self.capacity_scale
        r[K.BP_OA : K.BP_OF + 1] = CHEN_OCV
        r[K.BP_VCUT] = self.cutoff_v_per_cell
        return r

    @property
    def nominal_energy_wh(self) -> float:
        """Nominal energy (W h) at 3.7 V per cell."""
        return self.cells_in_series * 3.7 * self.cell_capacity_ah * self.capacity_scale


@dataclass(frozen=True)
class CircuitPackParams:
    """A pack of cells with the equations of ProgPy's BatteryCircuit (Daigle and Sankararaman
    2013, "Advanced methods for determining prediction uncertainty in model-based prognostics
    with application to planetary rovers", PHM 2013); defaults are that model's published cell
    parameters (an 18650-size Li-ion cell, 2.2 A h, EOD at 3.0 V). Units: C, F, ohm, V.

    Used as a second cell model so that the kernels can be cross-checked against progpy
    (``tests/hifi/test_progpy_oracle.py``). Capacity fade scales qMax, CMax and the Cb
    polynomial together (so the voltage curve keeps its shape over the new charge); power fade
    scales the resistances. Temperature is not modelled (in BatteryCircuit it does not feed back
    into the voltage).
    """

    cells_in_series: int = 1
    cutoff_v_per_cell: float = 3.0
    soc_initial: float = 1.0
    qmax_c: float = 7856.3254
    cmax_c: float = 7777.0
    cbp0_f: float = -230.0
    cbp1_f: float = 1.2
    cbp2_f: float = 2079.9
    cbp3_f: float = 27.055726
    rs_ohm: float = 0.0538926
    cs_f: float = 234.387
    rcp0_ohm: float = 0.0697776
    rcp1_ohm: float = 1.50528e-17
    rcp2: float = 37.223
    ccp_f: float = 14.8223
    rp_ohm: float = 1e4
    capacity_scale: float = 1.0
    resistance_scale: float = 1.0

    def row(self) -> np.ndarray:
        """The kernel parameter row (layout ``kernels.BP_*``, model 1)."""
        c = self.capacity_scale
        rs = self.resistance_scale
        r = np.zeros(K.BP_LEN)
        r[K.BP_MODEL] = 1.0
        r[K.BP_NS] = self.cells_in_series
        r[K.BP_Q] = self.cmax_c * c
        r[K.BP_SOC0] = self.soc_initial
        r[K.BP_VCUT] = self.cutoff_v_per_cell
        r[K.BP_QMAX] = self.qmax_c * c
        r[K.BP_CBP0 : K.BP_CBP3 + 1] = np.array(
            [self.cbp0_f, self.cbp1_f, self.cbp2_f, self.cbp3_f]) * c
        r[K.BP_RS] = self.rs_ohm * rs
        r[K.BP_CS] = self.cs_f
        r[K.BP_RCP0] = self.rcp0_ohm * rs
        r[K.BP_RCP1] = self.rcp1_ohm * rs
        r[K.BP_RCP2] = self.rcp2
        r[K.BP_CCP] = self.ccp_f
        r[K.BP_RP] = self.rp_ohm
        return r

    @property
    def nominal_energy_wh(self) -> float:
        """Nominal energy (W h) at 3.7 V per cell."""
        return self.cells_in_series * 3.7 * self.cmax_c * self.capacity_scale / 3600.0


def ocv_cell_v(soc: np.ndarray | float) -> np.ndarray:
    """Open-circuit voltage (V) of one cell at state of charge ``soc`` (vectorised)."""
    s = np.asarray(soc, dtype=float)
    a, b, c, d, e, f = CHEN_OCV
    return -a * np.exp(-b * s) + c + d * s - e * s**2 + f * s**3


class Battery:
    """Packs in parallel with their state; steps and predicts with the kernels.

    ``packs``: the pack parameters. State ``bs`` (n_packs, 2): charge drawn per pack (C) and RC
    voltage per cell (V). ``out`` (BO_LEN): last terminal voltage (V), current (A), SoC, and the
    energy integrals (J).
    """

    def __init__(self, packs: list[PackParams] | list[CircuitPackParams]):
        if not packs:
            raise ValueError("at least one pack")
        if len({type(p) for p in packs}) != 1:
            raise ValueError("all packs must use the same cell model")
        self.packs: list[PackParams | CircuitPackParams] = list(packs)
        self.params = np.vstack([p.row() for p in self.packs])
        self.state = np.zeros((len(self.packs), K.BS_LEN))
        self.out = np.zeros(K.BO_LEN)
        self.out[K.BO_V] = self.open_circuit_voltage_v()
        self.out[K.BO_SOC] = self.soc
        self.out[K.BO_OK] = 1.0
        self.out[K.BO_VF] = self.out[K.BO_V]

    @property
    def n_packs(self) -> int:
        """Number of packs in parallel."""
        return len(self.packs)

    @property
    def soc(self) -> float:
        """Mean state of charge of the packs (-)."""
        p = self.params
        return float(np.mean(p[:, K.BP_SOC0] - self.state[:, 0] / p[:, K.BP_Q]))

    @property
    def cutoff_v(self) -> float:
        """Pack cut-off voltage (V): the highest of the packs' cells-in-series times cut-off."""
        return float(np.max(self.params[:, K.BP_NS] * self.params[:, K.BP_VCUT]))

    @property
    def energy_drawn_j(self) -> float:
        """Integral of terminal voltage times current since the start (J)."""
        return float(self.out[K.BO_ETERM])

    def open_circuit_voltage_v(self) -> float:
        """Mean open-circuit pack voltage (V) at the current state (for the BatteryCircuit
        model: the no-load terminal voltage)."""
        p = self.params
        if p[0, K.BP_MODEL] > 0.5:
            return float(np.mean([p[j, K.BP_NS] * K.circuit_cell_voltages(p, self.state, j)[0]
                                  for j in range(self.n_packs)]))
        soc = p[:, K.BP_SOC0] - self.state[:, 0] / p[:, K.BP_Q]
        return float(np.mean(p[:, K.BP_NS] * ocv_cell_v(soc)))

    def apply_fade(self, capacity_scale: float = 1.0, resistance_scale: float = 1.0,
                   packs: list[int] | None = None) -> None:
        """Scale capacity and/or resistance of the given packs (default all), keeping the SoC.

        Capacity fade lowers Q (and C1 with it); the charge drawn is rescaled so that the state of
        charge is unchanged at the moment of the fade.
        """
        idx = range(self.n_packs) if packs is None else packs
        for j in idx:
            p = self.packs[j]
            soc = p.soc_initial - self.state[j, 0] / self.params[j, K.BP_Q]
            newp = replace(p, capacity_scale=p.capacity_scale * capacity_scale,
                           resistance_scale=p.resistance_scale * resistance_scale)
            self.packs[j] = newp
            self.params[j] = newp.row()
            self.state[j, 0] = (newp.soc_initial - soc) * self.params[j, K.BP_Q]

    def step(self, power_w: float, dt_s: float, kernels=K) -> bool:
        """Draw ``power_w`` (W) for ``dt_s`` (s). Returns False at cut-off or voltage collapse."""
        kernels.battery_step(float(power_w), float(dt_s), self.params, self.state, self.out)
        return bool(self.out[K.BO_OK] > 0.5)

    def time_to_eod_s(self, load_w: np.ndarray, dt_load_s: float = 1.0, dt_pred_s: float = 1.0,
                      horizon_s: float = 7200.0, kernels=K) -> float:
        """End-of-discharge time (s) from now under the predicted load ``load_w`` (W, every
        ``dt_load_s`` s; the last value holds afterwards), integrating with step ``dt_pred_s``."""
        return float(kernels.predict_eod(self.params, self.state, np.ascontiguousarray(
            load_w, dtype=float), float(dt_load_s), float(dt_pred_s), float(horizon_s)))


def reachability_margin(t_flight_s: float, t_eod_s: float) -> float:
    """Reachability margin RM = 1 - t_FlightTime / t_EOD (paper Eq. 2); -inf if t_EOD <= 0."""
    if t_eod_s <= 0.0:
        return float("-inf")
    return 1.0 - t_flight_s / t_eod_s
