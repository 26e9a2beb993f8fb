"""The Python package against the Rust CLI: the same plans, the same flights, the same
errors, the documented shapes. Needs the release `harness` binary (HARNESS, default
../target/release/harness) and the shipped scenarios."""

from __future__ import annotations

import csv
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import dtmpc

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
HARNESS = Path(os.environ.get("HARNESS", ROOT / "target" / "release" / "harness"))
TIMINGS = ("solve_ms", "total_solve_ms", "wall_seconds")


def harness(*args: str) -> None:
    subprocess.run([str(HARNESS), *args], cwd=ROOT, check=True, capture_output=True)


def without_timings(value):
    """A summary without its wall-clock fields (the only ones two runs may differ in)."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if not k.endswith(TIMINGS)}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


@pytest.mark.parametrize("name", ["wing-rock-dtmpc", "collision-dtmpc", "adtmpc-min-time"])
def test_a_plan_equals_the_cli_plan_to_the_last_printed_digit(name: str, tmp_path: Path) -> None:
    sc = dtmpc.load_scenario(SCENARIOS / f"{name}.toml")
    p = dtmpc.plan(sc)
    harness("plan", f"scenarios/{name}.toml", "--out", str(tmp_path))
    cli = json.loads((tmp_path / "summary.json").read_text())
    assert without_timings(p.summary) == without_timings(cli)
    assert p.certified and cli["certified"]
    header, table = read_csv(tmp_path / "plan.csv")
    n, m = p.y.shape
    assert table.shape == (n, 1 + 9 * m)
    printed = np.vectorize(lambda v: float(f"{v:.9e}"))
    assert np.array_equal(printed(p.t), table[:, 0])
    for i in range(m):
        for j, array in enumerate(
            [p.y, p.ydot, p.yddot, p.u, p.alpha, p.phi, p.omega, p.phi_max, p.omega_max]
        ):
            column = 1 + 9 * i + j
            assert np.array_equal(printed(array[:, i]), table[:, column]), header[column]


@pytest.mark.parametrize(
    ("name", "float", "disturbance"),
    [("wing-rock-dtmpc", "f32", "sign-of-s"), ("collision-dtmpc", "f64", "bang-bang")],
)
def test_a_flight_equals_the_cli_flight_bit_for_bit(
    name: str, float: str, disturbance: str, tmp_path: Path
) -> None:
    sc = dtmpc.load_scenario(SCENARIOS / f"{name}.toml")
    f = dtmpc.fly(
        sc, dtmpc.plan(sc), float=float, disturbance=disturbance, noise_over_d=0.5, seed=7
    )
    harness(
        "fly", f"scenarios/{name}.toml", "--float", float, "--disturbance", disturbance,
        "--noise", "0.5", "--seed", "7", "--out", str(tmp_path),
    )
    cli = json.loads((tmp_path / "summary.json").read_text())
    assert f.summary == cli["run"]
    assert f.violations == 0
    header, table = read_csv(tmp_path / "trace.csv")
    m, p = f.y.shape[1], f.theta_lo.shape[1]
    assert table.shape == (len(f.t), 1 + 11 * m + 2 * p)
    assert np.array_equal(f.t, table[:, 0])
    per_output = [f.y, f.ydot, f.yref, f.ydotref, f.u, f.s, f.phi, f.omega, f.alpha, f.d, f.accel]
    for i in range(m):
        for j, array in enumerate(per_output):
            assert np.array_equal(array[:, i], table[:, 1 + 11 * i + j]), header[1 + 11 * i + j]
    for j in range(p):
        assert np.array_equal(f.theta_lo[:, j], table[:, 1 + 11 * m + 2 * j])
        assert np.array_equal(f.theta_hi[:, j], table[:, 2 + 11 * m + 2 * j])


def test_a_flight_keeps_every_sample_inside_its_tube_and_the_floats_differ() -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "wing-rock-dtmpc.toml")
    p = dtmpc.plan(sc)
    single = dtmpc.fly(sc, p, float="f32", disturbance={"kind": "sinusoid", "frequency_hz": 0.2})
    double = dtmpc.fly(sc, p, float="f64", disturbance={"kind": "sinusoid", "frequency_hz": 0.2})
    for f in (single, double):
        assert np.all(np.abs(f.s) <= f.phi)
        assert np.all(np.abs(f.y - f.yref) <= f.omega)
    assert not np.array_equal(single.u, double.u)
    assert np.max(np.abs(single.y - double.y)) < 1e-3


def test_arrays_have_the_documented_shapes_and_dtypes() -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "collision-dtmpc.toml")
    p = dtmpc.plan(sc)
    n = len(p.t)
    assert p.t.shape == (n,) and p.t.dtype == np.float64
    for a in (p.y, p.ydot, p.yddot, p.u, p.alpha, p.phi, p.omega, p.phi_max, p.omega_max):
        assert a.shape == (n, 3) and a.dtype == np.float64
    assert np.all(p.phi_max >= p.phi)
    f = dtmpc.fly(sc, p, every_period=True)
    rows = len(f.t)
    assert rows == round(p.t[-1] / 2e-3)
    for a in (f.y, f.ydot, f.yref, f.ydotref, f.u, f.s, f.phi, f.omega, f.alpha, f.d, f.accel):
        assert a.shape == (rows, 3) and a.dtype == np.float64
    assert f.theta_lo.shape == (rows, 1) and f.theta_hi.shape == (rows, 1)
    run = dtmpc.hil(dtmpc.load_scenario(SCENARIOS / "wing-rock-adtmpc.toml"))
    tr = run["trace"]
    assert tr["t"].shape[0] == tr["y"].shape[0] and tr["y"].shape[1] == 1


def test_smid_on_a_flight_shrinks_the_box_and_never_excludes_the_truth() -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "collision-dtmpc.toml")
    f = dtmpc.fly(sc, dtmpc.plan(sc), noise_over_d=0.5, seed=2, every_period=True)
    d = f.summary["theta_lo0"]  # the prior, [C_d lo]
    assert sc.truth is not None
    truth = sc.truth[0]
    # Sample k: the state and the measured acceleration at t_k, the command held since t_{k-1}.
    k = slice(1, 2001)
    manual = dict(y=f.y[k], ydot=f.ydot[k], u=f.u[0:2000], accel=f.accel[k])
    samples = f.samples
    for name, array in manual.items():
        assert np.array_equal(samples[name][:2000], array), name
    h = dtmpc.smid(
        "drag3d", manual["y"], manual["ydot"], manual["u"], manual["accel"],
        theta_lo=np.array(d), theta_hi=np.array(f.summary["theta_hi0"]),
        disturbance_bound=np.full(3, 0.5), noise_bound=np.full(3, 0.25),
        update_every=20, gravity=[0.0, 0.0, -9.8],
    )
    lo, hi = h["theta_lo"][:, 0], h["theta_hi"][:, 0]
    assert lo.shape == hi.shape == (1 + 2000 // 20,)
    assert h["sample"][0] == -1 and h["sample"][-1] == 1999
    assert np.all(lo <= truth) and np.all(truth <= hi), "the truth stays inside"
    assert np.all(np.diff(hi - lo) <= 0), "the box never grows"
    assert hi[-1] - lo[-1] < 0.2 * (hi[0] - lo[0])
    assert "inconsistent" not in h["status"]
    with pytest.raises(dtmpc.DtmpcError, match="every_period"):
        dtmpc.fly(sc, dtmpc.plan(sc)).samples


def test_a_campaign_stops_when_its_progress_callback_raises() -> None:
    def fail(done: int, runs: int) -> None:
        raise RuntimeError(f"stop at {done}/{runs}")

    with pytest.raises(RuntimeError, match="stop at"):
        dtmpc.montecarlo("drag3d", runs=2000, seed=1, progress=fail)


def test_a_dict_float_reads_back_exactly() -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "collision-dtmpc.toml")
    tables = sc.tables
    tables["collision"]["disturbance_bound"] = 0.1 * 3  # 0.30000000000000004
    back = dtmpc.scenario_from_dict(tables, "exact").tables
    assert back["collision"]["disturbance_bound"] == 0.1 * 3


def test_a_campaign_reports_no_violation_and_calls_back_its_progress() -> None:
    seen: list[tuple[int, int]] = []
    c = dtmpc.montecarlo("wing-rock", runs=16, seed=5, progress=lambda d, n: seen.append((d, n)))
    assert c["runs"] == 16 and c["violations"] == 0 and c["smid_truth_excluded"] == 0
    assert c["model"] == "wing-rock"
    assert seen and seen[-1] == (16, 16)


def test_host_in_the_loop_over_a_faulty_link_equals_the_cli(tmp_path: Path) -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "wing-rock-adtmpc.toml")
    run = dtmpc.hil(sc, seed=3, drop=0.05, corrupt=0.01)
    harness("hil", "scenarios/wing-rock-adtmpc.toml", "--seed", "3", "--drop", "0.05",
            "--corrupt", "0.01", "--out", str(tmp_path))
    cli = json.loads((tmp_path / "summary.json").read_text())
    run.pop("trace")
    skip = ("realtime_factor", "realtime_factor_without_planning", "replan_latency_ms",
            "planning_seconds", "max_lag_ms")
    assert {k: v for k, v in without_timings(run).items() if k not in skip} == {
        k: v for k, v in without_timings(cli).items() if k not in skip
    }
    assert run["violations"] == 0 and run["truth_always_inside"]


def test_errors_raise_with_the_rust_messages(tmp_path: Path) -> None:
    with pytest.raises(dtmpc.ScenarioError) as e:
        dtmpc.load_scenario(tmp_path / "missing.toml")
    assert "missing.toml" in str(e.value) and e.value.file.endswith("missing.toml")
    bad = (SCENARIOS / "wing-rock-dtmpc.toml").read_text().replace("lambda = ", "lambda = -")
    with pytest.raises(dtmpc.ScenarioError) as e:
        dtmpc.scenario_from_toml(bad, "bad.toml")
    assert e.value.key == "wing_rock.lambda" and "> 0" in e.value.reason
    assert isinstance(e.value, ValueError)
    with pytest.raises(dtmpc.ScenarioError):
        dtmpc.scenario_from_dict({"collision": {"r0": [0, 0, 0]}}, "partial")
    sc = dtmpc.load_scenario(SCENARIOS / "wing-rock-dtmpc.toml")
    p = dtmpc.plan(sc)
    with pytest.raises(ValueError, match="f32"):
        dtmpc.fly(sc, p, float="f16")
    with pytest.raises(ValueError, match="sign-of-s"):
        dtmpc.fly(sc, p, disturbance="gusts")
    with pytest.raises(ValueError, match="unknown field"):
        dtmpc.fly(sc, p, disturbance={"kind": "sinusoid", "frequency_hz": 0.5, "frequncy": 2})
    with pytest.raises(ValueError, match="unknown field `bound`"):
        dtmpc.fly(sc, p, disturbance={"kind": "sign_of_s", "bound": 2})
    with pytest.raises(ValueError, match="hold_s"):
        dtmpc.fly(sc, p, disturbance={"kind": "uniform_random", "hold_s": 0.0})
    other = dtmpc.scenario_from_dict(sc.tables | {"description": "a variant"}, "variant")
    with pytest.raises(dtmpc.DtmpcError, match="another scenario"):
        dtmpc.fly(other, p)
    by_kind = dtmpc.fly(sc, p, disturbance="uniform_random")
    by_name = dtmpc.fly(sc, p, disturbance="uniform")
    by_dict = dtmpc.fly(sc, p, disturbance={"kind": "uniform_random", "hold_s": 0.05})
    assert np.array_equal(by_kind.d, by_name.d) and np.array_equal(by_dict.d, by_name.d)
    tables = sc.tables
    tables["wing_rock"]["bogus_key"] = 1
    with pytest.raises(dtmpc.ScenarioError) as e:
        dtmpc.scenario_from_dict(tables, "bogus")
    assert e.value.key == "wing_rock" and e.value.reason.startswith("unknown field `bogus_key`")
    with pytest.raises(dtmpc.DtmpcError, match="wing-rock truth"):
        dtmpc.fly(sc, p, truth=[0.1])
    collision = dtmpc.load_scenario(SCENARIOS / "collision-dtmpc.toml")
    with pytest.raises(dtmpc.DtmpcError, match="another scenario"):
        dtmpc.fly(collision, p)  # a wing-rock plan for a collision scenario
    with pytest.raises(TypeError):
        dtmpc.plan("scenarios/wing-rock-dtmpc.toml")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shipped"):
        dtmpc.montecarlo("user", runs=1, progress=False)
    with pytest.raises(dtmpc.DtmpcError, match="finite"):
        dtmpc.fly(sc, p, truth=[float("nan")] * 4)
    with pytest.raises(dtmpc.DtmpcError, match="outside the box"):
        dtmpc.fly(sc, p, truth=[1e300] * 4)
    with pytest.raises(dtmpc.DtmpcError, match="drop"):
        dtmpc.hil(dtmpc.load_scenario(SCENARIOS / "wing-rock-adtmpc.toml"), drop=2.0)
    with pytest.raises(ValueError, match=r"shape \(n, m\)"):
        z = np.zeros(3)
        dtmpc.smid("drag3d", z, z, z, z, [0], [1], [1] * 3, [1] * 3)
    with pytest.raises(ValueError, match="lower bound above upper bound"):
        z = np.zeros((2, 3))
        dtmpc.smid("drag3d", z, z, z, z, [1], [0], [1] * 3, [1] * 3)
    impossible = dtmpc.load_scenario(SCENARIOS / "collision-constant-bound.toml")
    q = dtmpc.plan(impossible)
    assert not q.certified and q.status["kind"] != "solved"
    assert q.y.shape == q.omega_max.shape and np.isnan(q.omega_max).all()
    with pytest.raises(dtmpc.DtmpcError, match="no certified plan"):
        dtmpc.fly(impossible, q)


def test_a_scenario_from_a_dict_plans_like_its_file() -> None:
    import tomllib

    tables = tomllib.loads((SCENARIOS / "wing-rock-dtmpc.toml").read_text())
    from_dict = dtmpc.plan(dtmpc.scenario_from_dict(tables, "wing-rock-dtmpc"))
    from_file = dtmpc.plan(dtmpc.load_scenario(SCENARIOS / "wing-rock-dtmpc.toml"))
    assert np.array_equal(from_dict.phi, from_file.phi)
    assert without_timings(from_dict.summary) == without_timings(from_file.summary)


def test_a_scenarios_tables_read_back_into_it_and_a_changed_value_changes_the_plan() -> None:
    sc = dtmpc.load_scenario(SCENARIOS / "adtmpc-min-time.toml")  # extends a base file
    tables = sc.tables
    assert tables["collision"]["minimum_time"]["t_min"] > 0
    again = dtmpc.scenario_from_dict(tables, sc.name)
    assert without_timings(dtmpc.plan(again).summary) == without_timings(dtmpc.plan(sc).summary)
    base = dtmpc.load_scenario(SCENARIOS / "collision-dtmpc.toml")
    tables = base.tables
    tables["collision"]["disturbance_bound"] *= 1.5
    bigger = dtmpc.plan(dtmpc.scenario_from_dict(tables, "more-d"))
    assert bigger.certified
    assert bigger.summary["max_omega"] > dtmpc.plan(base).summary["max_omega"]
