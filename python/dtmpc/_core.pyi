"""Type stubs of the extension module `dtmpc._core` (re-exported by `dtmpc`)."""

from __future__ import annotations

import os
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

class DtmpcError(Exception):
    """The DTMPC core refused a request (its message names the reason)."""

class ScenarioError(ValueError):
    """A scenario was rejected."""

    file: str
    key: str
    """The dotted key (empty for a parse error)."""
    reason: str

class Scenario:
    """A validated scenario (`[wing_rock]` or `[collision]`, `[flight]`, `[truth]`)."""

    @property
    def name(self) -> str: ...
    @property
    def problem(self) -> str:
        """"collision" or "wing_rock"."""
    @property
    def truth(self) -> Optional[list[float]]:
        """The simulated truth θ* (`[truth].theta`)."""
    @property
    def tables(self) -> dict[str, Any]:
        """The file's tables (`extends` resolved, defaults filled in); `scenario_from_dict`
        reads them back into the same scenario."""

class Plan:
    """A planned scenario: `harness plan`'s summary.json and plan.csv as Python values.

    Arrays have shape (n,) for `t` and (n, m) otherwise: n grid points, m outputs."""

    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def status(self) -> dict[str, Any]:
        """{"kind": "solved"}, {"kind": "iteration_limit"}, {"kind": "infeasible", "binding": str},
        {"kind": "certification_failed", "constraint": str, "by": float},
        {"kind": "solver_error", "message": str}."""
    @property
    def certified(self) -> bool:
        """Usable and certified (SPEC §4: flown, it keeps every constraint)."""
    @property
    def margins(self) -> list[tuple[str, float]]:
        """Each constraint family's worst margin (limit − value; ≥ 0 holds)."""
    @property
    def cost(self) -> float: ...
    @property
    def scp_iterations(self) -> int: ...
    @property
    def solve_ms(self) -> float: ...
    @property
    def t(self) -> FloatArray: ...
    @property
    def y(self) -> FloatArray: ...
    @property
    def ydot(self) -> FloatArray: ...
    @property
    def yddot(self) -> FloatArray: ...
    @property
    def u(self) -> FloatArray:
        """Feedforward u* (nominal model)."""
    @property
    def alpha(self) -> FloatArray:
        """Bandwidth α (SPEC §3)."""
    @property
    def phi(self) -> FloatArray:
        """Certified Φ at the grid points (SPEC §3)."""
    @property
    def omega(self) -> FloatArray:
        """Certified Ω at the grid points (SPEC §3)."""
    @property
    def phi_max(self) -> FloatArray:
        """Largest certified Φ from each grid point to the next."""
    @property
    def omega_max(self) -> FloatArray:
        """Largest certified Ω from each grid point to the next."""

class Flight:
    """One closed-loop flight. Arrays: (n,) for `t`, (n, m) per output, (n, p) per parameter;
    n logged control periods."""

    @property
    def summary(self) -> dict[str, Any]: ...
    @property
    def violations(self) -> int:
        """Fine-grid tube violations (0 when the guarantee holds, SPEC §3)."""
    @property
    def t(self) -> FloatArray: ...
    @property
    def y(self) -> FloatArray: ...
    @property
    def ydot(self) -> FloatArray: ...
    @property
    def yref(self) -> FloatArray: ...
    @property
    def ydotref(self) -> FloatArray: ...
    @property
    def u(self) -> FloatArray: ...
    @property
    def s(self) -> FloatArray:
        """The sliding variable s = ė + λe (SPEC §2)."""
    @property
    def phi(self) -> FloatArray: ...
    @property
    def omega(self) -> FloatArray: ...
    @property
    def alpha(self) -> FloatArray: ...
    @property
    def d(self) -> FloatArray: ...
    @property
    def accel(self) -> FloatArray:
        """The accelerometer's reading at t (with the previous period's command; what SMID got)."""
    @property
    def samples(self) -> dict[str, FloatArray]:
        """SMID's samples (SPEC §6) for `smid`: {"y", "ydot", "u", "accel"} of shape (n − 1, m),
        the state and measured acceleration at t_k with the command held since t_{k−1}.
        Needs `fly(..., every_period=True)`; raises DtmpcError otherwise."""
    @property
    def theta_lo(self) -> FloatArray: ...
    @property
    def theta_hi(self) -> FloatArray: ...

def load_scenario(path: Union[str, os.PathLike[str]]) -> Scenario: ...
def scenario_from_toml(text: str, name: str = "<string>") -> Scenario: ...
def scenario_from_dict(tables: Mapping[str, Any], name: str = "<dict>") -> Scenario: ...
def plan(scenario: Scenario) -> Plan:
    """Plan and certify (SPEC §3–§5, §7). An uncertified plan is returned, not raised."""

def fly(
    scenario: Scenario,
    plan: Plan,
    float: str = "f32",
    disturbance: Union[None, str, Mapping[str, Any]] = None,
    noise_over_d: float = 0.0,
    seed: int = 0,
    truth: Optional[Sequence[float]] = None,
    every_period: bool = False,
) -> Flight:
    """One closed-loop flight with the firmware core in `float` ("f32" or "f64").
    `disturbance`: "zero", "constant", "sinusoid" (default, 0.5 Hz), "uniform",
    "white-noise", "bang-bang", "sign-of-s", or a dict such as
    {"kind": "sinusoid", "frequency_hz": 0.2}."""

def montecarlo(
    model: str = "drag3d",
    runs: int = 100,
    seed: int = 1,
    float: str = "f32",
    progress: Optional[Callable[[int, int], Any]] = None,
) -> dict[str, Any]: ...
def smid(
    model: str,
    y: FloatArray,
    ydot: FloatArray,
    u: FloatArray,
    accel: FloatArray,
    theta_lo: FloatArray,
    theta_hi: FloatArray,
    disturbance_bound: FloatArray,
    noise_bound: FloatArray,
    update_every: int = 1,
    float: str = "f64",
    gravity: Optional[Sequence[float]] = None,
) -> dict[str, Any]:
    """Set-membership identification (SPEC §6) on samples of shape (n, m) for "drag3d"
    (m = 3, p = 1; `gravity`, default [0, 0, -9.81]) or "wing_rock" (m = 1, p = 4).
    Returns {"theta_lo": (k+1, p), "theta_hi": (k+1, p), "sample": (k+1,) int64,
    "status": list[str]}: the prior, then the box after each update."""

def hil(
    scenario: Scenario,
    noise_over_d: float = 0.0,
    seed: int = 1,
    drop: float = 0.0,
    corrupt: float = 0.0,
    duplicate: float = 0.0,
    delay: float = 0.0,
    record_trace: bool = True,
) -> dict[str, Any]:
    """ADTMPC host in the loop (SPEC §7) over a faulty link: `harness hil`'s summary.json,
    with "trace" ({"t": (n,), "y", "ydot", "u", "d": (n, m)}) when `record_trace`."""
