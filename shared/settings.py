"""Planning settings: TCP limits and cycle, from the robot config unless overridden."""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from shared.config import RobotConfig
from shared.errors import InputError


@dataclass(frozen=True)
class PlanSettings:
    """TCP limits (m/s, m/s^2, m/s^3) and the PLC cycle (s); None = take the robot's value.

    A blank speed is always as fast as every limit allows and a given one is a cap the planner
    lowers where a limit needs it (services.timescaler.planning).  ``strict``: keep the given
    speeds and limits and fail instead of lowering them.  ``path_limits``: a_max / j_max (and the
    points' a / j) bound the motion along the path only, as in the thesis; the robot's own TCP
    and joint limits still bound the whole vector.  ``fastest``: accepted for compatibility, a
    no-op (what ``--fastest`` did is the default)."""

    v_max: float | None = None
    a_max: float | None = None
    j_max: float | None = None
    cycle: float | None = None
    fastest: bool = False
    strict: bool = False
    path_limits: bool = False

    def __post_init__(self) -> None:
        for name in ("v_max", "a_max", "j_max", "cycle"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not value > 0 or value == float("inf")):
                raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {value!r}",
                                 column=name, value=value)

    def resolve(self, robot: RobotConfig) -> "PlanSettings":
        """Fill every None from the robot config."""
        return replace(self,
                       v_max=self.v_max if self.v_max is not None else robot.tcp.velocity,
                       a_max=self.a_max if self.a_max is not None else robot.tcp.acceleration,
                       j_max=self.j_max if self.j_max is not None else robot.tcp.jerk,
                       cycle=self.cycle if self.cycle is not None else robot.cycle)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PlanSettings":
        return cls(**{k: data.get(k) for k in ("v_max", "a_max", "j_max", "cycle")},
                   fastest=bool(data.get("fastest", False)), strict=bool(data.get("strict", False)),
                   path_limits=bool(data.get("path_limits", False)))
