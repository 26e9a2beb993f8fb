//! The `harness` exit-code policy, the same for every command (README, `harness::cli`):
//! 0 pass, 1 a guarantee or target failed, 2 bad input or usage.

use std::path::Path;
use std::process::Command;

fn harness(args: &[&str]) -> (i32, String, String) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(env!("CARGO_BIN_EXE_harness"))
        .args(args)
        .current_dir(&root)
        .output()
        .expect("the harness binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> String {
    let dir = std::env::temp_dir().join(format!("harness-cli-{}-{name}", std::process::id()));
    dir.display().to_string()
}

#[test]
fn a_certified_plan_exits_0_and_prints_its_summary_as_the_last_line() {
    let out = scratch("plan-ok");
    let (code, stdout, _) = harness(&[
        "plan",
        "scenarios/wing-rock-dtmpc.toml",
        "--out",
        &out,
        "--json",
    ]);
    assert_eq!(code, 0, "{stdout}");
    let last = stdout.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(last).expect("the last line is JSON");
    assert_eq!(v["certified"], serde_json::Value::Bool(true));
    let written = std::fs::read_to_string(Path::new(&out).join("summary.json")).unwrap();
    assert_eq!(written, last, "summary.json and --json are the same text");
}

#[test]
fn a_scenario_without_a_certified_plan_exits_1() {
    let out = scratch("plan-infeasible");
    let (code, stdout, _) = harness(&[
        "plan",
        "scenarios/collision-constant-bound.toml",
        "--out",
        &out,
    ]);
    assert_eq!(code, 1, "{stdout}");
}

#[test]
fn bad_input_and_usage_exit_2_with_a_message() {
    let (code, _, err) = harness(&["plan", "scenarios/no-such-file.toml"]);
    assert_eq!(code, 2);
    assert!(err.contains("no-such-file"), "{err}");
    let (code, _, err) = harness(&["reproduce", "fig-9-9"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown id") && err.contains("fig-4-1"),
        "{err}"
    );
    let (code, _, err) = harness(&["reproduce", "fig-4-1", "--runs", "0"]);
    assert_eq!(code, 2, "{err}");
    let (code, _, err) = harness(&["hil", "scenarios/wing-rock-dtmpc.toml", "--speed", "2"]);
    assert_eq!(code, 2);
    assert!(err.contains("--clock wall"), "{err}");
    let (code, _, err) = harness(&["run", "scenarios/wing-rock-dtmpc.toml", "--noise", "-1"]);
    assert_eq!(code, 2, "{err}");
    let (code, _, _) = harness(&["merge", "/no/such/shard.json"]);
    assert_eq!(code, 2);
    // clap's own usage errors.
    let (code, _, _) = harness(&["plan"]);
    assert_eq!(code, 2);
    let (code, _, _) = harness(&["no-such-command"]);
    assert_eq!(code, 2);
}

#[test]
fn a_flight_of_a_certified_plan_exits_0_and_writes_a_full_precision_trace() {
    let out = scratch("fly");
    let (code, stdout, err) = harness(&[
        "fly",
        "scenarios/wing-rock-dtmpc.toml",
        "--float",
        "f64",
        "--disturbance",
        "sign-of-s",
        "--noise",
        "0.5",
        "--seed",
        "4",
        "--out",
        &out,
        "--json",
    ]);
    assert_eq!(code, 0, "{stdout}{err}");
    let v: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default()).expect("JSON");
    assert_eq!(v["run"]["violations"], 0);
    assert_eq!(v["flight"]["float"], "f64");
    assert_eq!(v["flight"]["disturbance"]["kind"], "sign_of_s");
    let trace = std::fs::read_to_string(Path::new(&out).join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 11 + 2 * 4, "{header:?}");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    // Every logged period is in the trace, each |s| inside its Φ.
    assert_eq!(rows.len(), 1200);
    let (s, phi) = (
        header.iter().position(|h| *h == "s0").unwrap(),
        header.iter().position(|h| *h == "Phi0").unwrap(),
    );
    assert!(rows.iter().all(|r| r[s].abs() <= r[phi]));
    let (code, _, err) = harness(&[
        "fly",
        "scenarios/wing-rock-dtmpc.toml",
        "--disturbance",
        "gusts",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("sign-of-s"), "{err}");
}
