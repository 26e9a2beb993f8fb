//! # dtmpc — the DTMPC project from Python
//!
//! The extension module `dtmpc._core` (the package `dtmpc` re-exports it): thin bindings of
//! the Rust crates, so a Python user plans, flies and identifies with the very code the CLI
//! and the firmware run.
//!
//! | function | what | Rust | SPEC |
//! |---|---|---|---|
//! | [`load_scenario`], [`scenario_from_toml`], [`scenario_from_dict`] | a validated scenario | `host_planner::scenario` | — |
//! | [`plan`] | plan and certify (status, certificate, arrays) | `host_planner::planning::plan_scenario` | §3–§5, §7 |
//! | [`fly`] | one closed-loop flight in `f32`/`f64` | `harness::experiments::flight` | §2, §3 |
//! | [`montecarlo`] | a random-scenario campaign, with progress | `harness::experiments::montecarlo` | §3, §6 |
//! | [`smid`] | set-membership identification on arrays of samples | `firmware_core::smid` | §6 |
//! | [`hil`] | ADTMPC host in the loop, with link faults | `harness::hil::missions::scenario_hil` | §7 |
//!
//! Every long call releases the GIL. Errors become Python exceptions with the Rust
//! messages: `ScenarioError` (a `ValueError`, with `file`, `key`, `reason`) for a bad
//! scenario, `DtmpcError` for everything else the core refuses; a bad argument type is a
//! `TypeError`, a bad value a `ValueError`.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use firmware_core::model::{Model, OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::smid::{Sample, Smid, SmidStatus};
use firmware_core::Real;
use harness::experiments::flight::{fly_plan, FlightRecord, FlightSpec, Trace};
use harness::experiments::montecarlo::{campaign_until, shipped_model, FloatKind};
use harness::hil::missions::{scenario_hil, HilOptions, NodeSite};
use harness::sim::disturbance::DisturbanceKind;
use host_planner::planning::{plan_scenario, Planned};
use host_planner::scp::ScpSettings;
use nalgebra::SVector;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(
    _core,
    DtmpcError,
    PyException,
    "The DTMPC core refused a request (its message names the reason)."
);
create_exception!(
    _core,
    ScenarioError,
    PyValueError,
    "A scenario was rejected: `file`, `key` (dotted, empty for a parse error) and `reason`."
);

/// A scenario error as a Python exception with its fields as attributes.
fn scenario_err(py: Python<'_>, e: &host_planner::scenario::ScenarioError) -> PyErr {
    let err = ScenarioError::new_err(e.to_string());
    let value = err.value(py);
    let _ = value.setattr("file", e.file.as_str());
    let _ = value.setattr("key", e.key.as_str());
    let _ = value.setattr("reason", e.reason.as_str());
    err
}

/// A harness error as a Python exception (a scenario error keeps its fields).
fn harness_err(py: Python<'_>, e: harness::Error) -> PyErr {
    match &e {
        harness::Error::Planner(host_planner::Error::Scenario(s)) => scenario_err(py, s),
        _ => DtmpcError::new_err(e.to_string()),
    }
}

fn planner_err(py: Python<'_>, e: host_planner::Error) -> PyErr {
    harness_err(py, harness::Error::Planner(e))
}

/// A Rust value as the Python object `json.loads` makes of its JSON (dicts, lists, floats
/// that round-trip exactly).
fn to_python(py: Python<'_>, value: &impl serde::Serialize) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| DtmpcError::new_err(e.to_string()))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A Python object (dict, list, str, number) as JSON text, by `json.dumps`.
fn to_json(obj: &Bound<'_, PyAny>) -> PyResult<String> {
    obj.py()
        .import("json")?
        .call_method1("dumps", (obj,))?
        .extract()
}

fn float_kind(name: &str) -> PyResult<FloatKind> {
    match name {
        "f32" => Ok(FloatKind::F32),
        "f64" => Ok(FloatKind::F64),
        other => Err(PyValueError::new_err(format!(
            "float must be \"f32\" or \"f64\", not {other:?}"
        ))),
    }
}

/// A row-major `rows × cols` table as a 2-D float64 array.
fn table<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    flat: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    Array2::from_shape_vec((rows, cols), flat)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| DtmpcError::new_err(e.to_string()))
}

/// A validated scenario file (`[wing_rock]` or `[collision]`, `[flight]`, `[truth]`).
#[pyclass(module = "dtmpc._core", frozen)]
pub struct Scenario {
    inner: host_planner::scenario::Scenario,
}

#[pymethods]
impl Scenario {
    /// The scenario's name (its file's `name` key).
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    /// `"collision"` or `"wing_rock"`.
    #[getter]
    fn problem(&self) -> &'static str {
        match self.inner.problem {
            host_planner::scenario::Problem::Collision(_) => "collision",
            host_planner::scenario::Problem::WingRock(_) => "wing_rock",
        }
    }
    /// The simulated truth `θ*` (`[truth].theta`), or `None`.
    #[getter]
    fn truth(&self) -> Option<Vec<f64>> {
        self.inner.truth().ok().map(<[f64]>::to_vec)
    }
    /// The scenario as the tables of its file (`extends` resolved, defaults filled in): a
    /// dict that [`scenario_from_dict`] reads back into the same scenario; change a value and
    /// read it back to vary a scenario.
    #[getter]
    fn tables(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let t = self.inner.tables().map_err(|e| scenario_err(py, &e))?;
        to_python(py, &t)
    }
    fn __repr__(&self) -> String {
        format!(
            "Scenario(name={:?}, problem={:?})",
            self.inner.name,
            self.problem()
        )
    }
}

/// Reads and validates a scenario file (`extends` resolved relative to it).
#[pyfunction]
fn load_scenario(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Scenario> {
    host_planner::scenario::Scenario::load(&path)
        .map(|inner| Scenario { inner })
        .map_err(|e| scenario_err(py, &e))
}

/// Parses and validates a scenario from TOML text (`name` names it in errors).
#[pyfunction]
#[pyo3(signature = (text, name = "<string>"))]
fn scenario_from_toml(py: Python<'_>, text: &str, name: &str) -> PyResult<Scenario> {
    host_planner::scenario::Scenario::parse(text, name)
        .map(|inner| Scenario { inner })
        .map_err(|e| scenario_err(py, &e))
}

/// Builds and validates a scenario from a dict with the file's tables (`{"collision":
/// {...}, "truth": {"theta": [0.15]}}`); `None` values are not allowed (TOML has none).
#[pyfunction]
#[pyo3(signature = (tables, name = "<dict>"))]
fn scenario_from_dict(
    py: Python<'_>,
    tables: &Bound<'_, PyDict>,
    name: &str,
) -> PyResult<Scenario> {
    let json: serde_json::Value = serde_json::from_str(&to_json(tables.as_any())?)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let value = toml::Value::try_from(json)
        .map_err(|e| PyValueError::new_err(format!("{name}: not representable as TOML: {e}")))?;
    let text = toml::to_string(&value).map_err(|e| PyValueError::new_err(e.to_string()))?;
    scenario_from_toml(py, &text, name)
}

/// A planned scenario: the plan, its status and certificate, as the CLI's `summary.json`
/// and `plan.csv` give them.
#[pyclass(module = "dtmpc._core", frozen)]
pub struct Plan {
    planned: Planned,
    summary: serde_json::Value,
    /// The scenario it was planned for (a flight checks it flies that one).
    scenario: host_planner::scenario::Scenario,
}

impl Plan {
    fn column<'py>(
        &self,
        py: Python<'py>,
        field: fn(&host_planner::plan::OutputPlan) -> &Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = &self.planned.plan;
        let (n, m) = (p.t.len(), p.outputs.len());
        // A plan without a certified tube has no Φ, Ω: NaN there, as in plan.csv.
        let flat = (0..n)
            .flat_map(|k| {
                p.outputs
                    .iter()
                    .map(move |o| field(o).get(k).copied().unwrap_or(f64::NAN))
            })
            .collect();
        table(py, n, m, flat)
    }
}

#[pymethods]
impl Plan {
    /// `summary.json` of `harness plan` as a dict (status, certified, margins, cost, …).
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, &self.summary)
    }
    /// The status: `{"kind": "solved"}`, `{"kind": "infeasible", "binding": …}`, …
    #[getter]
    fn status(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, &self.planned.plan.status)
    }
    /// The plan is usable and its tube certified (SPEC §4: flown, it keeps every
    /// constraint).
    #[getter]
    fn certified(&self) -> bool {
        self.planned.certified()
    }
    /// Each checked constraint family's worst margin (limit − value; `≥ 0` holds).
    #[getter]
    fn margins(&self) -> Vec<(String, f64)> {
        self.planned
            .plan
            .certificate
            .margins
            .iter()
            .map(|(c, m)| (c.name().to_string(), *m))
            .collect()
    }
    /// Final cost.
    #[getter]
    fn cost(&self) -> f64 {
        self.planned.plan.cost
    }
    /// SCP iterations.
    #[getter]
    fn scp_iterations(&self) -> usize {
        self.planned.plan.scp_iterations
    }
    /// Wall time of the solve (ms).
    #[getter]
    fn solve_ms(&self) -> f64 {
        self.planned.plan.solve_ms
    }
    /// Grid times, shape `(n,)`.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.planned.plan.t.clone())
    }
    /// `y*`, shape `(n, m)`.
    #[getter]
    fn y<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.y)
    }
    /// `ẏ*`, shape `(n, m)`.
    #[getter]
    fn ydot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.ydot)
    }
    /// `ÿ*`, shape `(n, m)`.
    #[getter]
    fn yddot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.yddot)
    }
    /// Feedforward `u*`, shape `(n, m)`.
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.u)
    }
    /// Bandwidth `α`, shape `(n, m)`.
    #[getter]
    fn alpha<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.alpha)
    }
    /// Certified `Φ` at the grid points, shape `(n, m)` (SPEC §3).
    #[getter]
    fn phi<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.phi)
    }
    /// Certified `Ω` at the grid points, shape `(n, m)` (SPEC §3).
    #[getter]
    fn omega<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.omega)
    }
    /// Largest certified `Φ` from each grid point to the next, shape `(n, m)`.
    #[getter]
    fn phi_max<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.phi_max)
    }
    /// Largest certified `Ω` from each grid point to the next, shape `(n, m)`.
    #[getter]
    fn omega_max<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.column(py, |o| &o.omega_max)
    }
    fn __repr__(&self) -> String {
        let p = &self.planned.plan;
        format!(
            "Plan(status={:?}, certified={}, knots={}, outputs={}, cost={})",
            p.status,
            self.planned.certified(),
            p.t.len(),
            p.outputs.len(),
            p.cost
        )
    }
}

/// Plans a scenario (wing rock: Problem 7; collision: Problem 6, receding horizon or
/// minimum time as the file asks) and certifies its tube on the fine grid (SPEC §4). An
/// uncertified plan is returned with its status, not raised.
#[pyfunction]
fn plan(py: Python<'_>, scenario: &Scenario) -> PyResult<Plan> {
    let sc = &scenario.inner;
    let planned = py
        .detach(|| plan_scenario(sc, &ScpSettings::default(), |_| {}))
        .map_err(|e| planner_err(py, e))?;
    let summary = planned.summary(sc);
    Ok(Plan {
        planned,
        summary,
        scenario: sc.clone(),
    })
}

/// One closed-loop flight: its summary and trace.
#[pyclass(module = "dtmpc._core", frozen)]
pub struct Flight {
    record: FlightRecord,
    every_period: bool,
}

impl Flight {
    fn outputs<'py>(&self, py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let tr = &self.record.trace;
        table(py, tr.rows, tr.outputs, v.to_vec())
    }
    fn params<'py>(&self, py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let tr = &self.record.trace;
        table(py, tr.rows, tr.params, v.to_vec())
    }
    fn trace(&self) -> &Trace {
        &self.record.trace
    }
}

#[pymethods]
impl Flight {
    /// The run's summary (violations, worst `|s|/Φ`, `|ỹ|/Ω`, SMID boxes, …) as `summary.json`'s
    /// `run` of `harness fly`.
    #[getter]
    fn summary(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, &self.record.summary)
    }
    /// Fine-grid tube violations (SPEC §3: 0 when the guarantee holds).
    #[getter]
    fn violations(&self) -> usize {
        self.record.summary.violations
    }
    /// Times of the logged periods, shape `(n,)`.
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.trace().t.clone())
    }
    /// `y`, shape `(n, m)`.
    #[getter]
    fn y<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().y)
    }
    /// `ẏ`, shape `(n, m)`.
    #[getter]
    fn ydot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().ydot)
    }
    /// The reference `y*`, shape `(n, m)`.
    #[getter]
    fn yref<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().yref)
    }
    /// The reference `ẏ*`, shape `(n, m)`.
    #[getter]
    fn ydotref<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().ydotref)
    }
    /// The command `u`, shape `(n, m)`.
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().u)
    }
    /// The sliding variable `s = ẏ − ẏ* + λ(y − y*)` (SPEC §2), shape `(n, m)`.
    #[getter]
    fn s<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().s)
    }
    /// The firmware's `Φ`, shape `(n, m)`.
    #[getter]
    fn phi<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().phi)
    }
    /// The firmware's `Ω`, shape `(n, m)`.
    #[getter]
    fn omega<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().omega)
    }
    /// `α`, shape `(n, m)`.
    #[getter]
    fn alpha<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().alpha)
    }
    /// The disturbance `d`, shape `(n, m)`.
    #[getter]
    fn d<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().d)
    }
    /// The accelerometer's reading at `t` (with the previous period's command; what SMID
    /// got), shape `(n, m)`.
    #[getter]
    fn accel<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.outputs(py, &self.trace().accel)
    }
    /// SMID's samples of the flight (SPEC §6), for [`smid`]: for each logged period
    /// `k ≥ 1` the state and the measured acceleration at `t_k` with the command held since
    /// `t_{k−1}`, as `{"y", "ydot", "u", "accel"}` of shape `(n − 1, m)`. Needs a flight
    /// logged with `every_period=True` (otherwise the held command is not in the trace).
    #[getter]
    fn samples<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        if !self.every_period {
            return Err(DtmpcError::new_err(
                "samples need every control period: fly with every_period=True",
            ));
        }
        let tr = self.trace();
        let (n, m) = (tr.rows.saturating_sub(1), tr.outputs);
        let out = PyDict::new(py);
        let later = |v: &[f64]| v.get(m..).unwrap_or_default().to_vec();
        out.set_item("y", table(py, n, m, later(&tr.y))?)?;
        out.set_item("ydot", table(py, n, m, later(&tr.ydot))?)?;
        out.set_item("u", table(py, n, m, tr.u[..n * m].to_vec())?)?;
        out.set_item("accel", table(py, n, m, later(&tr.accel))?)?;
        Ok(out)
    }
    /// SMID box lower corner, shape `(n, p)`.
    #[getter]
    fn theta_lo<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.params(py, &self.trace().theta_lo)
    }
    /// SMID box upper corner, shape `(n, p)`.
    #[getter]
    fn theta_hi<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.params(py, &self.trace().theta_hi)
    }
    fn __repr__(&self) -> String {
        let s = &self.record.summary;
        format!(
            "Flight(rows={}, violations={}, max_s_over_phi={}, max_err_over_omega={})",
            self.record.trace.rows, s.violations, s.max_s_over_phi, s.max_err_over_omega
        )
    }
}

/// Flies `plan` (a certified plan of `scenario`) once, closed loop, with the firmware core
/// in `float` against the true plant (`truth`, or the scenario's `[truth]`): the tube is
/// checked on the fine grid (SPEC §3), SMID runs on the node's schedule (SPEC §6).
/// `disturbance` is a name (`"sinusoid"`, `"sign-of-s"`, …) or a dict
/// (`{"kind": "sinusoid", "frequency_hz": 0.5}`).
#[pyfunction]
#[pyo3(signature = (scenario, plan, float = "f32", disturbance = None, noise_over_d = 0.0, seed = 0, truth = None, every_period = false))]
#[allow(clippy::too_many_arguments)]
fn fly(
    py: Python<'_>,
    scenario: &Scenario,
    plan: &Plan,
    float: &str,
    disturbance: Option<&Bound<'_, PyAny>>,
    noise_over_d: f64,
    seed: u64,
    truth: Option<Vec<f64>>,
    every_period: bool,
) -> PyResult<Flight> {
    let disturbance = match disturbance {
        None => DisturbanceKind::Sinusoid { frequency_hz: 0.5 },
        Some(d) => match d.extract::<String>() {
            Ok(name) => {
                DisturbanceKind::named(&name).map_err(|e| PyValueError::new_err(e.to_string()))?
            }
            Err(_) => DisturbanceKind::from_json(&to_json(d)?)
                .map_err(|e| PyValueError::new_err(e.to_string()))?,
        },
    };
    let spec = FlightSpec {
        float: float_kind(float)?,
        disturbance,
        noise_over_d,
        seed,
        truth,
        every_period,
    };
    if plan.scenario != scenario.inner {
        return Err(DtmpcError::new_err(format!(
            "the plan was planned for another scenario ({:?}), not this {:?}",
            plan.scenario.name, scenario.inner.name
        )));
    }
    let (sc, p) = (&scenario.inner, &plan.planned.plan);
    let record = py
        .detach(|| fly_plan(sc, p, &spec))
        .map_err(|e| harness_err(py, e))?;
    Ok(Flight {
        record,
        every_period,
    })
}

/// A Monte Carlo campaign of `runs` random scenarios of a shipped model (`"drag3d"`,
/// `"wing-rock"`): random true `θ ∈ Θ`, admissible disturbances (a third adversarial),
/// initial errors inside the tube; the tube checked on the fine grid (SPEC §3) and SMID's
/// soundness (SPEC §6) in every run. `progress(done, runs)` is called about ten times a
/// second from the calling thread. Returns the summary dict (the CLI's `--json`).
#[pyfunction]
#[pyo3(signature = (model = "drag3d", runs = 100, seed = 1, float = "f32", progress = None))]
fn montecarlo(
    py: Python<'_>,
    model: &str,
    runs: usize,
    seed: u64,
    float: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<Py<PyAny>> {
    let model = shipped_model(model).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let float = float_kind(float)?;
    let (done, stop) = (AtomicUsize::new(0), AtomicBool::new(false));
    let summary = std::thread::scope(|s| -> PyResult<_> {
        let tick = || {
            done.fetch_add(1, Ordering::Relaxed);
        };
        let stop = &stop;
        let job = s.spawn(move || campaign_until(model, float, runs, seed, &tick, stop));
        // The calling thread reports progress and listens for Ctrl-C; on either's error it
        // stops the campaign (runs not yet started are skipped) and waits with the GIL
        // released.
        let mut failure = None;
        loop {
            let finished = py.detach(|| {
                std::thread::sleep(std::time::Duration::from_millis(100));
                job.is_finished()
            });
            let report = py.check_signals().and_then(|()| match &progress {
                Some(cb) => cb.call1(py, (done.load(Ordering::Relaxed), runs)).map(drop),
                None => Ok(()),
            });
            if let Err(e) = report {
                stop.store(true, Ordering::Relaxed);
                failure = Some(e);
                break;
            }
            if finished {
                break;
            }
        }
        let result = py.detach(|| job.join());
        if let Some(e) = failure {
            return Err(e);
        }
        result.map_err(|_| DtmpcError::new_err("the campaign thread panicked"))
    })?
    .map_err(|e| harness_err(py, e))?;
    to_python(py, &summary)
}

/// Runs SMID (SPEC §6: each sample a slab of parameters consistent with `D` and the noise
/// bound `N`; the box the tightest sound one over the window of the last 32) on arrays of
/// samples `y`, `ydot`, `u`, `accel` of shape `(n, m)` for a shipped model (`"drag3d"`,
/// with `gravity`; `"wing_rock"`), from the prior box `[theta_lo, theta_hi]`, an update
/// after every `update_every` samples. Returns `{"theta_lo": (k+1, p), "theta_hi": (k+1, p),
/// "sample": (k+1,), "status": [k]}`: the prior, then the box after each update and the
/// index of the last sample it saw.
#[pyfunction]
#[pyo3(signature = (model, y, ydot, u, accel, theta_lo, theta_hi, disturbance_bound, noise_bound, update_every = 1, float = "f64", gravity = None))]
#[allow(clippy::too_many_arguments)]
fn smid<'py>(
    py: Python<'py>,
    model: &str,
    y: PyReadonlyArray2<'py, f64>,
    ydot: PyReadonlyArray2<'py, f64>,
    u: PyReadonlyArray2<'py, f64>,
    accel: PyReadonlyArray2<'py, f64>,
    theta_lo: PyReadonlyArray1<'py, f64>,
    theta_hi: PyReadonlyArray1<'py, f64>,
    disturbance_bound: PyReadonlyArray1<'py, f64>,
    noise_bound: PyReadonlyArray1<'py, f64>,
    update_every: usize,
    float: &str,
    gravity: Option<[f64; 3]>,
) -> PyResult<Bound<'py, PyDict>> {
    let arrays = [&y, &ydot, &u, &accel];
    let shape = y.as_array().shape().to_vec();
    if arrays
        .iter()
        .any(|a| a.as_array().shape() != shape.as_slice())
    {
        return Err(PyValueError::new_err(
            "y, ydot, u and accel must have the same shape (n, m)",
        ));
    }
    let samples = Samples {
        n: shape[0],
        m: shape[1],
        y: y.as_array().iter().copied().collect(),
        ydot: ydot.as_array().iter().copied().collect(),
        u: u.as_array().iter().copied().collect(),
        accel: accel.as_array().iter().copied().collect(),
        theta: (theta_lo.as_array().to_vec(), theta_hi.as_array().to_vec()),
        disturbance: disturbance_bound.as_array().to_vec(),
        noise: noise_bound.as_array().to_vec(),
        update_every: update_every.max(1), // 0 is taken as 1
    };
    let float = float_kind(float)?;
    let history = py.detach(|| match (model, float) {
        ("drag3d", FloatKind::F32) => samples.identify::<f32, 3, 1, _>(&Drag3d::<f32>::new(
            SVector::from(gravity.unwrap_or([0.0, 0.0, -9.81])).map(|v| v as f32),
        )),
        ("drag3d", FloatKind::F64) => samples.identify::<f64, 3, 1, _>(&Drag3d::<f64>::new(
            SVector::from(gravity.unwrap_or([0.0, 0.0, -9.81])),
        )),
        ("wing_rock" | "wing-rock", FloatKind::F32) => samples.identify::<f32, 1, 4, _>(&WingRock),
        ("wing_rock" | "wing-rock", FloatKind::F64) => samples.identify::<f64, 1, 4, _>(&WingRock),
        (other, _) => Err(format!(
            "no shipped model {other:?} for SMID: \"drag3d\" or \"wing_rock\""
        )),
    });
    let h = history.map_err(PyValueError::new_err)?;
    let out = PyDict::new(py);
    let k = h.sample.len();
    out.set_item("theta_lo", table(py, k, h.p, h.lo)?)?;
    out.set_item("theta_hi", table(py, k, h.p, h.hi)?)?;
    out.set_item("sample", PyArray1::from_vec(py, h.sample))?;
    out.set_item("status", h.status)?;
    Ok(out)
}

/// Samples for [`smid`], flat row-major.
struct Samples {
    n: usize,
    m: usize,
    y: Vec<f64>,
    ydot: Vec<f64>,
    u: Vec<f64>,
    accel: Vec<f64>,
    theta: (Vec<f64>, Vec<f64>),
    disturbance: Vec<f64>,
    noise: Vec<f64>,
    update_every: usize,
}

/// The boxes SMID went through.
struct History {
    p: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
    sample: Vec<i64>,
    status: Vec<String>,
}

impl Samples {
    fn identify<T: Real, const M: usize, const P: usize, Mo: Model<T, M, P>>(
        &self,
        model: &Mo,
    ) -> Result<History, String> {
        if self.m != M {
            return Err(format!(
                "the samples have {} outputs; the model has {M}",
                self.m
            ));
        }
        // Samples to the nearest `T`; the box and the bounds outward, so that they stay sound.
        let cast = |v: &[f64], round: fn(f64) -> T| v.iter().map(|x| round(*x)).collect::<Vec<T>>();
        let check = |name: &str, v: &[f64], n: usize| {
            if v.len() == n {
                Ok(())
            } else {
                Err(format!(
                    "{name} has {} values; the model needs {n}",
                    v.len()
                ))
            }
        };
        check("theta_lo", &self.theta.0, P)?;
        check("theta_hi", &self.theta.1, P)?;
        check("disturbance_bound", &self.disturbance, M)?;
        check("noise_bound", &self.noise, M)?;
        let theta = ParamBox::new(
            SVector::<T, P>::from_iterator(cast(&self.theta.0, T::lit_down)),
            SVector::<T, P>::from_iterator(cast(&self.theta.1, T::lit_up)),
        )
        .map_err(|e| e.to_string())?;
        let unc = Uncertainty::new(
            theta,
            SVector::<T, M>::from_iterator(cast(&self.disturbance, T::lit_up)),
        )
        .map_err(|e| e.to_string())?;
        let mut smid =
            Smid::<T, M, P, 32>::new(theta, SVector::from_iterator(cast(&self.noise, T::lit_up)))
                .map_err(|e| e.to_string())?;
        let mut h = History {
            p: P,
            lo: Vec::new(),
            hi: Vec::new(),
            sample: Vec::new(),
            status: Vec::new(),
        };
        let mut record = |smid: &Smid<T, M, P, 32>, k: i64| {
            h.lo.extend(smid.theta().lo().iter().map(|v| v.to_f64()));
            h.hi.extend(smid.theta().hi().iter().map(|v| v.to_f64()));
            h.sample.push(k);
        };
        record(&smid, -1);
        let mut statuses = Vec::new();
        for k in 0..self.n {
            let row =
                |v: &[f64]| SVector::<T, M>::from_iterator(cast(&v[k * M..(k + 1) * M], T::lit));
            let sample = Sample {
                x: OutputState::new(row(&self.y), row(&self.ydot)),
                u: row(&self.u),
                accel: row(&self.accel),
            };
            smid.push(model, &unc, &sample)
                .map_err(|e| format!("sample {k}: {e}"))?;
            if (k + 1) % self.update_every == 0 {
                let report = smid.update();
                statuses.push(match report.status {
                    SmidStatus::Updated { shrunk: true } => "shrunk",
                    SmidStatus::Updated { shrunk: false } => "unchanged",
                    SmidStatus::NothingToDo => "nothing_to_do",
                    SmidStatus::SolverLimit => "solver_limit",
                    SmidStatus::Inconsistent => "inconsistent",
                });
                record(&smid, k as i64);
            }
        }
        h.status = statuses.into_iter().map(String::from).collect();
        Ok(h)
    }
}

/// Host-in-the-loop ADTMPC on a scenario (collision: minimum time; wing rock: bandwidth):
/// plant and planner talk to the controller node through frames only, over a link that
/// drops, corrupts, duplicates or delays frames; the node's SMID boxes trigger re-plans
/// (SPEC §7). The defaults are `harness hil`'s (seed 1, no noise, no faults). Returns
/// `harness hil`'s `summary.json` as a dict, with `"trace"` (every control period: `t`,
/// `y`, `ydot`, `u`, `d` as arrays) when `record_trace`.
#[pyfunction]
#[pyo3(signature = (scenario, noise_over_d = 0.0, seed = 1, drop = 0.0, corrupt = 0.0, duplicate = 0.0, delay = 0.0, record_trace = true))]
#[allow(clippy::too_many_arguments)]
fn hil<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    noise_over_d: f64,
    seed: u64,
    drop: f64,
    corrupt: f64,
    duplicate: f64,
    delay: f64,
    record_trace: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let opts = HilOptions {
        noise_over_d,
        seed,
        faults: harness::link::FaultConfig {
            drop,
            corrupt,
            duplicate,
            delay,
            max_delay_ticks: 20,
            seed: seed.wrapping_mul(7919),
        },
        record_trace,
        clock: harness::hil::Clock::LockStep,
    };
    let sc = &scenario.inner;
    let run = py
        .detach(|| scenario_hil(sc, &opts, NodeSite::InProcess, |_| {}))
        .map_err(|e| harness_err(py, e))?;
    let mut value =
        serde_json::to_value(&run.summary).map_err(|e| DtmpcError::new_err(e.to_string()))?;
    if let Some(obj) = value.as_object_mut() {
        obj.insert("link".into(), "inproc".into());
    }
    let out = to_python(py, &value)?.into_bound(py);
    if record_trace {
        let tr = &run.summary.trace;
        let m = tr.first().map_or(0, |r| r.y.len());
        let trace = PyDict::new(py);
        trace.set_item(
            "t",
            PyArray1::from_vec(py, tr.iter().map(|r| r.t).collect()),
        )?;
        let fields: [(&str, RowField); 4] = [
            ("y", |r| &r.y),
            ("ydot", |r| &r.ydot),
            ("u", |r| &r.u),
            ("d", |r| &r.d),
        ];
        for (name, f) in fields {
            let flat = tr.iter().flat_map(|r| f(r).iter().copied()).collect();
            trace.set_item(name, table(py, tr.len(), m, flat)?)?;
        }
        out.set_item("trace", trace)?;
    }
    Ok(out)
}

/// One per-output column of a recorded host-in-the-loop row.
type RowField = fn(&harness::hil::TraceRow) -> &Vec<f64>;

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("DtmpcError", m.py().get_type::<DtmpcError>())?;
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add_class::<Scenario>()?;
    m.add_class::<Plan>()?;
    m.add_class::<Flight>()?;
    m.add_function(wrap_pyfunction!(load_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_from_toml, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_from_dict, m)?)?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(fly, m)?)?;
    m.add_function(wrap_pyfunction!(montecarlo, m)?)?;
    m.add_function(wrap_pyfunction!(smid, m)?)?;
    m.add_function(wrap_pyfunction!(hil, m)?)?;
    Ok(())
}
