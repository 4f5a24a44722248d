//! `shoal report RUN_DIR` (the README) on a real run folder: the figures of the paper's §4.2 as PNG
//! and SVG, and one self-contained `report.html`; a bad folder is a one-line error, exit 2.

use std::path::Path;
use std::time::Duration;

use shoal_tests::{describe, shoal};

fn run_into(dir: &Path, duration: &str) {
    let out = shoal(
        &[
            "run",
            "--engine",
            "inline",
            "--quiet",
            "--duration",
            duration,
            "--no-report",
            "--out",
            dir.to_str().expect("path"),
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));
}

#[test]
fn report_writes_every_figure_and_a_self_contained_page() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = tmp.path().join("run");
    run_into(&dir, "20");
    // --no-report: whatever is drawn below is `shoal report`'s work, not the run's.
    assert!(!dir.join("figures").exists() && !dir.join("report.html").exists());

    let out = shoal(
        &["report", dir.to_str().expect("path")],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", describe(&out));

    let figures = dir.join("figures");
    for stem in [
        "fig4_trajectories",
        "fig5_positions",
        "fig6_kinematics",
        "fig7_error",
        "fig8_control_triggers",
        "fig9_estimators",
    ] {
        let png = std::fs::read(figures.join(format!("{stem}.png")))
            .unwrap_or_else(|e| panic!("{stem}.png: {e}"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{stem}.png is a PNG");
        let svg = std::fs::read_to_string(figures.join(format!("{stem}.svg")))
            .unwrap_or_else(|e| panic!("{stem}.svg: {e}"));
        assert!(svg.contains("<svg"), "{stem}.svg is an SVG");
    }

    let html = std::fs::read_to_string(dir.join("report.html")).expect("report.html");
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        6,
        "six figures embedded"
    );
    for external in ["src=\"http", "href=\"http", "<link", "<script", "url("] {
        assert!(!html.contains(external), "report.html loads {external}");
    }
    for s in [
        "Table 2",
        "Communication",
        "Faults",
        "Scenario",
        "USV 1",
        "AUV 5",
    ] {
        assert!(html.contains(s), "report.html lacks {s:?}");
    }
    // The paper scenario: the paper's Table 2 beside Shoal's.
    assert!(html.contains("class=paper>0.09<"), "paper RMSE of USV 1");
    // Shoal's own figures, as metrics.json has them (4 decimals below 0.1 m, 3 above).
    let m = shoal_tests::metrics(&dir);
    for f in m["followers"].as_array().expect("followers") {
        let rmse = f["rmse_m"].as_f64().expect("rmse");
        let cell = if rmse >= 0.1 {
            format!("{rmse:.3}")
        } else {
            format!("{rmse:.4}")
        };
        let row = format!(
            "<td>{}</td><td>{}</td><td>{}</td><td>{cell}</td>",
            f["id"],
            f["name"].as_str().expect("name"),
            f["kind"].as_str().expect("kind")
        );
        assert!(html.contains(&row), "report.html lacks the row {row}");
    }
}

#[test]
fn report_of_a_bad_folder_is_a_one_line_error_and_exit_2() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let missing = tmp.path().join("no-such-run");
    let out = shoal(
        &["report", missing.to_str().expect("path")],
        Duration::from_secs(20),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains("no-such-run"), "names the folder: {err}");
    assert!(!err.contains("panicked"), "{err}");

    // A run folder whose trajectory is cut mid-row.
    let dir = tmp.path().join("run");
    run_into(&dir, "5");
    let traj = dir.join("trajectory.csv");
    let text = std::fs::read_to_string(&traj).expect("trajectory");
    std::fs::write(&traj, &text[..text.len() / 2]).expect("truncate");
    let out = shoal(
        &["report", dir.to_str().expect("path")],
        Duration::from_secs(20),
    );
    assert_eq!(out.status.code(), Some(2), "{}", describe(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains("trajectory.csv:"),
        "names file and line: {err}"
    );
}
