//! CSV logging of a run: one row per logged control period.

use crate::sim::closed_loop::LogRow;
use crate::Error;
use std::path::Path;

/// Writes `rows` to `path` with header `t`, per output `y{i},ydot{i},yref{i},ydotref{i},u{i},s{i},Phi{i},Omega{i},alpha{i},d{i}`,
/// then per parameter `theta_lo{j},theta_hi{j}`.
pub fn write_log<const M: usize, const P: usize>(
    path: &Path,
    rows: &[LogRow<M, P>],
) -> Result<(), Error> {
    log_csv(path, rows).map_err(|e| Error::file(path, e))
}

fn log_csv<const M: usize, const P: usize>(
    path: &Path,
    rows: &[LogRow<M, P>],
) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["t".to_string()];
    for i in 0..M {
        for name in [
            "y", "ydot", "yref", "ydotref", "u", "s", "Phi", "Omega", "alpha", "d",
        ] {
            header.push(format!("{name}{i}"));
        }
    }
    for j in 0..P {
        header.push(format!("theta_lo{j}"));
        header.push(format!("theta_hi{j}"));
    }
    w.write_record(&header)?;
    for r in rows {
        let mut rec = vec![r.t];
        for i in 0..M {
            rec.extend([
                r.x.y[i],
                r.x.ydot[i],
                r.r.y[i],
                r.r.ydot[i],
                r.u[i],
                r.s[i],
                r.phi[i],
                r.omega[i],
                r.alpha[i],
                r.d[i],
            ]);
        }
        for j in 0..P {
            rec.extend([r.theta_lo[j], r.theta_hi[j]]);
        }
        w.write_record(rec.iter().map(|v| format!("{v:.9e}")))?;
    }
    w.flush()?;
    Ok(())
}

/// Writes a plan to `path`: header `t`, then per output `i`
/// `y{i},ydot{i},yddot{i},u{i},alpha{i},Phi{i},Omega{i},Phimax{i},Omegamax{i}` — the last
/// two the largest certified values from this grid point to the next (the certificate's
/// interval maxima; on the last row, the last point's values).
pub fn write_plan(path: &Path, plan: &host_planner::plan::Plan) -> Result<(), Error> {
    plan_csv(path, plan).map_err(|e| Error::file(path, e))
}

fn plan_csv(path: &Path, plan: &host_planner::plan::Plan) -> Result<(), csv::Error> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["t".to_string()];
    for i in 0..plan.outputs.len() {
        for name in [
            "y", "ydot", "yddot", "u", "alpha", "Phi", "Omega", "Phimax", "Omegamax",
        ] {
            header.push(format!("{name}{i}"));
        }
    }
    w.write_record(&header)?;
    for (k, t) in plan.t.iter().enumerate() {
        let mut rec = vec![*t];
        for o in &plan.outputs {
            let at = |v: &Vec<f64>| v.get(k).copied().unwrap_or(f64::NAN);
            rec.extend([
                at(&o.y),
                at(&o.ydot),
                at(&o.yddot),
                at(&o.u),
                at(&o.alpha),
                at(&o.phi),
                at(&o.omega),
                at(&o.phi_max),
                at(&o.omega_max),
            ]);
        }
        w.write_record(rec.iter().map(|v| format!("{v:.9e}")))?;
    }
    w.flush()?;
    Ok(())
}

/// Writes numeric rows as CSV under a header.
pub fn write_table<H: AsRef<str>>(
    path: &Path,
    header: &[H],
    rows: &[Vec<f64>],
) -> Result<(), Error> {
    let e = |e: csv::Error| Error::file(path, e);
    let mut w = csv::Writer::from_path(path).map_err(e)?;
    w.write_record(header.iter().map(|h| h.as_ref()))
        .map_err(e)?;
    for r in rows {
        w.write_record(r.iter().map(|v| v.to_string())).map_err(e)?;
    }
    w.flush().map_err(|e| Error::file(path, e))
}

/// Writes serialisable rows as CSV (a header from the field names, one line per row).
pub fn write_rows<T: serde::Serialize>(path: &Path, rows: &[T]) -> Result<(), Error> {
    let mut w = csv::Writer::from_path(path).map_err(|e| Error::file(path, e))?;
    for r in rows {
        w.serialize(r).map_err(|e| Error::file(path, e))?;
    }
    w.flush().map_err(|e| Error::file(path, e))
}
