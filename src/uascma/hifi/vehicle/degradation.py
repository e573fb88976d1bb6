"""Battery degradation: power fade, capacity fade, battery health, sudden low-voltage event.

Paper, "Battery Health": BH = Good with neither fade, Medium with power fade or capacity fade
(not both), Poor with both, constant during a flight. Here the fades are changes of the pack
model of :mod:`uascma.hifi.vehicle.battery` (Thevenin cells, Chen and Rincon-Mora 2006):

- power fade: higher internal resistance (R0 and R1 scaled by ``resistance_scale`` >= 1); the
  same power then draws more current at a lower terminal voltage and loses more in the cells;
- capacity fade: lower capacity (Q scaled by ``capacity_scale`` <= 1, the RC capacitance with
  it, as ProgPy's BatteryCircuit needs qMax, CMax and Cb scaled together).

The magnitudes are the ``[battery.fade]`` numbers of ``configs/hifi.toml`` (one source for the
pack model and for BH). The paper's "sudden low battery voltage event" is an optional injected
fault (:class:`LowVoltageEvent`): at a time, one pack's internal resistance jumps (a damaged cell
or a failing connector), so that the terminal voltage sags under load from then on.
"""

from __future__ import annotations

from dataclasses import dataclass

FADE_CHOICES = ("none", "power", "capacity", "both")


@dataclass(frozen=True)
class BatteryFade:
    """Which fades a pack has, and how large they are.

    ``power``: power fade present; ``capacity``: capacity fade present; ``resistance_scale``
    (>= 1, multiple of new) and ``capacity_scale`` (in (0, 1], fraction of new) their sizes.
    """

    power: bool
    capacity: bool
    resistance_scale: float
    capacity_scale: float

    def __post_init__(self) -> None:
        if not self.resistance_scale >= 1.0:
            raise ValueError(f"resistance_scale must be >= 1, got {self.resistance_scale}")
        if not 0.0 < self.capacity_scale <= 1.0:
            raise ValueError(f"capacity_scale must be in (0, 1], got {self.capacity_scale}")

    @property
    def battery_health(self) -> str:
        """BH: ``G`` (no fade), ``M`` (one of the two), ``P`` (both)."""
        return ("G", "M", "P")[int(self.power) + int(self.capacity)]

    @property
    def name(self) -> str:
        """``none``, ``power``, ``capacity`` or ``both``."""
        if self.power and self.capacity:
            return "both"
        return "power" if self.power else ("capacity" if self.capacity else "none")

    @property
    def scales(self) -> tuple[float, float]:
        """(capacity scale, resistance scale) to apply to a healthy pack."""
        return (self.capacity_scale if self.capacity else 1.0,
                self.resistance_scale if self.power else 1.0)

    @classmethod
    def from_name(cls, name: str, resistance_scale: float, capacity_scale: float
                  ) -> BatteryFade:
        """From ``none | power | capacity | both`` and the sizes (a config's
        ``[battery.fade]``); ``ValueError`` otherwise."""
        if name not in FADE_CHOICES:
            raise ValueError(f"battery fade must be one of {', '.join(FADE_CHOICES)}, not {name!r}")
        return cls(power=name in ("power", "both"), capacity=name in ("capacity", "both"),
                   resistance_scale=resistance_scale, capacity_scale=capacity_scale)

    @classmethod
    def from_health(cls, health: str, medium: str, resistance_scale: float,
                    capacity_scale: float) -> BatteryFade:
        """The fade that BH = ``G | M | P`` stands for; ``medium`` says which single fade M is
        (the sizes and ``medium``: a config's ``[battery.fade]``)."""
        if health not in ("G", "M", "P"):
            raise ValueError(f"battery health must be G, M or P, not {health!r}")
        if medium not in ("capacity", "power"):
            raise ValueError(f"medium must be 'capacity' or 'power', not {medium!r}")
        name = {"G": "none", "M": medium, "P": "both"}[health]
        return cls.from_name(name, resistance_scale, capacity_scale)

    def apply(self, battery) -> None:
        """Degrade a healthy :class:`uascma.hifi.vehicle.battery.Battery` in place (all packs)."""
        cap, res = self.scales
        if cap != 1.0 or res != 1.0:
            battery.apply_fade(capacity_scale=cap, resistance_scale=res)


@dataclass(frozen=True)
class LowVoltageEvent:
    """A sudden low-voltage fault: at ``time_s`` the resistance of pack ``pack`` (0-based) is
    multiplied by ``resistance_scale``."""

    time_s: float
    pack: int
    resistance_scale: float

    def apply(self, battery) -> None:
        """Inject the fault into a :class:`uascma.hifi.vehicle.battery.Battery` now."""
        if not 0 <= self.pack < battery.n_packs:
            raise ValueError(f"pack {self.pack + 1} does not exist (battery has "
                             f"{battery.n_packs})")
        battery.apply_fade(resistance_scale=self.resistance_scale, packs=[self.pack])
