//! The paper scenario as docs/design.md §4.11 defines it, run end to end through the real binary:
//! Table 2's bounds (the paper's claim) and, tighter, Shoal's own measured figures (the guard
//! against a regression of the control law), the communication reduction and the fault figures.

use std::time::Duration;

use shoal_tests::{describe, metrics, shoal};

#[test]
fn paper_mission_meets_table_2_bounds_and_reports_the_faults() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out_dir = dir.path().join("run");
    let out_s = out_dir.to_str().expect("utf-8 path");
    let out = shoal(
        &["run", "--engine", "inline", "--quiet", "--out", out_s],
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", describe(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("run "),
        "the run id comes first: {stdout}"
    );
    assert!(
        stdout.contains("paper"),
        "summary beside the paper's table: {stdout}"
    );

    let m = metrics(&out_dir);
    assert_eq!(m["ticks"], 80_000);
    let followers = m["followers"].as_array().expect("followers");
    assert_eq!(followers.len(), 5);
    for (f, (name, rmse_measured, mae_measured, triggers_measured)) in
        followers.iter().zip(MEASURED)
    {
        assert_eq!(f["name"], name);
        let rmse = f["rmse_m"].as_f64().expect("rmse");
        let mae = f["mae_m"].as_f64().expect("mae");
        let triggers = f["triggers"].as_u64().expect("triggers");
        // The paper's Table 2 bounds (RMSE ≤ 0.15 m, MAE ≤ 0.11 m): the claim being reproduced.
        assert!(rmse <= 0.15, "{name}: RMSE {rmse} m > the paper's 0.15 m");
        assert!(mae <= 0.11, "{name}: MAE {mae} m > the paper's 0.11 m");
        // Shoal's own figures, within REGRESSION of what this law measures (the run is
        // deterministic; the margin is what counts as a regression of the control law).
        within(name, "RMSE (m)", rmse, rmse_measured);
        within(name, "MAE (m)", mae, mae_measured);
        within(name, "triggers", triggers as f64, triggers_measured);
    }
    let reduction = m["communication"]["reduction"].as_f64().expect("reduction");
    // The paper claims ≈ 99.6 %; the formation hold extrapolates the carried leader estimate,
    // which drifts on the sine and re-triggers every ~10 s (docs/decisions.md): 465 follower
    // samples against 40 000 periodic, 98.84 %. Guarded through the trigger counts above and here.
    assert!(
        (reduction - 0.988375).abs() < 0.002,
        "communication reduction {reduction}, measured 0.988375"
    );
    assert_eq!(m["communication"]["periodic_baseline"], 40_000);
    assert_eq!(m["communication"]["assumption1_violations"], 0);

    let faults = m["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 2);
    let usv2 = &faults[0];
    assert_eq!(usv2["target"], 2);
    assert_eq!(usv2["kind"], "effectiveness");
    let num = |f: &serde_json::Value, k: &str| {
        f[k].as_f64()
            .unwrap_or_else(|| panic!("fault {}: {k} missing in {f}", f["target"]))
    };
    // USV 2's surge loss: a response 4.8× the noise, recovered in 1.48 s; λ̂ falls to 0.90
    // (λ and a constant deficit are not separately identifiable, docs/design.md §4).
    within(
        "USV 2",
        "fault peak (m)",
        num(usv2, "peak_error_m"),
        0.010119,
    );
    within("USV 2", "recovery (s)", num(usv2, "recovery_s"), 1.48);
    assert_eq!(usv2["response"], true);
    let lambda = num(usv2, "lambda_hat_after");
    assert!(
        (lambda - 0.8999).abs() < 0.02,
        "λ̂ of USV 2 surge after its fault: {lambda}, measured 0.8999"
    );
    // AUV 4's +5 N·m yaw bias: the network learns 4.83 N·m of it, and the error does not rise
    // above the noise (no measurable response, so no recovery time).
    let auv4 = &faults[1];
    assert_eq!(auv4["target"], 4);
    within("AUV 4", "b̂ shift (N·m)", num(auv4, "bhat_shift"), 4.8273);
    within(
        "AUV 4",
        "fault peak (m)",
        num(auv4, "peak_error_m"),
        0.013984,
    );
    assert_eq!(auv4["response"], false);
    assert!(auv4["recovery_s"].is_null());
    for f in faults {
        let peak = num(f, "peak_error_m");
        assert!(peak < 0.19, "fault peak {peak} m above the paper's 0.19 m");
    }
    let digest = m["trace_digest"].as_str().expect("digest");
    assert_eq!(digest.len(), 64);
}

/// Shoal's measured figures of the paper scenario (inline, seed 1; `shoal run` and
/// metrics.json): name, RMSE (m), MAE (m), triggers in 800 s.
const MEASURED: [(&str, f64, f64, f64); 5] = [
    ("USV 1", 0.000_513, 0.000_473, 62.0),
    ("USV 2", 0.000_558, 0.000_456, 66.0),
    ("AUV 3", 0.008_674, 0.007_773, 76.0),
    ("AUV 4", 0.008_659, 0.007_761, 154.0),
    ("AUV 5", 0.008_641, 0.007_751, 107.0),
];

/// A regression is a figure more than 20 % off its measured value: a gain, feed-forward or
/// formation-error bug moves these by factors (a 10× worse error fails at once), while the
/// rounding of the constants above is below 0.1 %.
const REGRESSION: f64 = 0.2;

fn within(who: &str, what: &str, got: f64, measured: f64) {
    assert!(
        (got - measured).abs() <= REGRESSION * measured.abs(),
        "{who}: {what} {got}, measured {measured} (±{:.0} %)",
        100.0 * REGRESSION
    );
}
