//! Live fault injection: `shoal inject RUN_ID FAULT` against a running process-engine run. The
//! orchestrator validates the fault against the run's scenario exactly as a scripted one, lets it
//! start at the first tick nobody has been granted yet, hands it to the plant and the channel,
//! and writes it into `scenario.resolved.toml` with that start time – so re-running the recorded
//! scenario reproduces the run bit for bit.

use crate::term::out;
use std::path::{Path, PathBuf};

use shoal_processes::live::{InjectAnswer, send_inject};
use shoal_processes::{FaultIntake, registry};
use shoal_protocol::ScheduledFault;

use shoal_protocol::time::tick_seconds;

use crate::scenario::{Scenario, ScenarioError};

/// The orchestrator's side: the scenario as it grows.
pub(crate) struct LiveControl {
    scenario: Scenario,
    resolved: PathBuf,
}

/// The comment that carries what the user typed (`key=value` pairs) to the orchestrator, so
/// that its errors quote that instead of the TOML lines made from it.
const TYPED: &str = "# shoal inject: ";

/// Split `kind=bias target="AUV 4" channel=yaw value=5` into TOML lines (spaces inside quotes
/// or brackets stay). A word without `=` is a value with a space in it that lost its quotes.
fn pairs_to_toml(text: &str) -> Result<String, String> {
    let mut words = Vec::new();
    let mut cur = String::new();
    let mut quote = false;
    let mut depth = 0i32;
    for c in text.chars() {
        match c {
            '"' => quote = !quote,
            '[' | '{' if !quote => depth += 1,
            ']' | '}' if !quote => depth -= 1,
            _ => {}
        }
        if c.is_whitespace() && !quote && depth == 0 {
            if !cur.is_empty() {
                words.push(std::mem::take(&mut cur));
            }
        } else {
            cur.push(c);
        }
    }
    if !cur.is_empty() {
        words.push(cur);
    }
    let mut lines: Vec<String> = Vec::with_capacity(words.len());
    for w in &words {
        match w.split_once('=') {
            // `kind=bias` as people type it: a bare word that is not a TOML value is a string.
            Some((k, v)) if v.parse::<toml_edit::Value>().is_err() => {
                lines.push(format!("{}={:?}", k.trim(), v.trim()));
            }
            Some(_) => lines.push(w.clone()),
            None => {
                let hint = match lines.last().and_then(|l| l.split_once('=')) {
                    Some((k, v)) => format!(
                        "; a value with a space needs quotes: {k}=\"{} {w}\"",
                        v.trim_matches('"')
                    ),
                    None => String::new(),
                };
                return Err(format!("`{w}` in `{text}` is not a key=value pair{hint}"));
            }
        }
    }
    Ok(format!("[[fault]]\n{}\n{TYPED}{text}\n", lines.join("\n")))
}

/// What the user typed, when the fault text came from `key=value` pairs.
fn typed(text: &str) -> Option<&str> {
    text.lines().rev().find_map(|l| l.strip_prefix(TYPED))
}

/// A parse error in one line.
fn one_line(e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    let last = text
        .lines()
        .rfind(|l| !l.trim().is_empty() && !l.trim_start().starts_with('|'))
        .unwrap_or("invalid TOML");
    last.trim().to_string()
}

/// The fault text of `shoal inject`: a file of `[[fault]]` entries, or `key=value` pairs.
pub(crate) fn fault_text(arg: &str) -> Result<String, String> {
    let path = Path::new(arg);
    if path.is_file() {
        return std::fs::read_to_string(path).map_err(|e| format!("{arg}: cannot read: {e}"));
    }
    if arg.contains("[[fault]]") {
        return Ok(arg.to_string());
    }
    if !arg.contains('=') {
        return Err(format!(
            "{arg}: neither a file nor key=value pairs such as kind=bias target=4 channel=yaw value=5"
        ));
    }
    pairs_to_toml(arg)
}

impl FaultIntake for LiveControl {
    fn accept(
        &mut self,
        text: &str,
        earliest: u64,
        dt: f64,
    ) -> Result<Vec<ScheduledFault>, String> {
        LiveControl::accept(self, text, earliest, dt)
    }
}

impl LiveControl {
    /// The live faults of a run of `scenario` whose folder is `run_dir`.
    pub(crate) fn new(scenario: Scenario, run_dir: &Path) -> Self {
        Self {
            scenario,
            resolved: run_dir.join("scenario.resolved.toml"),
        }
    }

    /// Validate injected faults; each starts at `at_s` if it is given and not before tick
    /// `earliest`, else at tick `earliest`. Returns them scheduled, and records them.
    pub(crate) fn accept(
        &mut self,
        text: &str,
        earliest: u64,
        dt: f64,
    ) -> Result<Vec<ScheduledFault>, String> {
        let earliest_t = tick_seconds(earliest, dt);
        // Errors quote what the user typed when the text came from key=value pairs; the line
        // numbers of the TOML made from them would mean nothing to the user.
        let quote = |e: ScenarioError| match (typed(text), e) {
            (Some(t), ScenarioError::Invalid { key, message, .. }) => {
                let key = key.strip_prefix("fault[0].").unwrap_or(&key).to_string();
                format!("`{t}`: {key}: {message}")
            }
            (_, e) => e.to_string(),
        };
        // Pin the start time of every entry that has none or one in the past.
        let mut doc: toml_edit::DocumentMut = text
            .parse()
            .map_err(|e| format!("fault: {}", one_line(e)))?;
        let Some(entries) = doc
            .get_mut("fault")
            .and_then(|f| f.as_array_of_tables_mut())
        else {
            return Err("fault: no [[fault]] entry".into());
        };
        for entry in entries.iter_mut() {
            let at = entry
                .get("at_s")
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
            if at.is_none_or(|a| a < earliest_t) {
                entry.insert("at_s", toml_edit::value(earliest_t));
            }
        }
        let before = self.scenario.faults.len();
        let mut merged = self.scenario.clone();
        merged
            .merge_live_faults(&doc.to_string(), "inject")
            .map_err(quote)?;
        let schedule = merged.fault_schedule();
        let added: Vec<ScheduledFault> = schedule
            .faults
            .into_iter()
            .filter(|f| f.index >= before)
            .collect();
        if added.is_empty() {
            return Err(format!(
                "the run ends before t = {earliest_t} s, the next tick it could start at"
            ));
        }
        if added.iter().any(|f| f.start_tick < earliest) {
            return Err("a fault cannot start in the past".into());
        }
        self.scenario = merged;
        std::fs::write(&self.resolved, self.scenario.to_resolved_toml())
            .map_err(|e| format!("{}: {e}", self.resolved.display()))?;
        Ok(added)
    }
}

/// `shoal inject`: send the fault to the run and print the orchestrator's answer. Exit 0 if
/// accepted, 2 if the run refused it as invalid, 3 if the run could not be reached.
pub fn inject_main(run_id: &str, fault: &str) -> u8 {
    let text = match fault_text(fault) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    let Some(entry) = registry::find_live(run_id) else {
        eprintln!("error: no running simulation with id {run_id} (see `shoal ps`)");
        return 2;
    };
    match send_inject(run_id, &text) {
        Ok(InjectAnswer::Accepted(msg)) => {
            out!("{msg}");
            0
        }
        Ok(InjectAnswer::Refused(msg)) => {
            eprintln!("error: {msg}");
            2
        }
        Err(e) => {
            eprintln!("error: run {run_id} ({}): {e}", entry.scenario);
            3
        }
    }
}

/// `shoal ps`: the running simulations.
pub fn ps_main(json: bool) -> u8 {
    let live: Vec<_> = registry::entries()
        .into_iter()
        .filter(registry::RunEntry::alive)
        .collect();
    if json {
        out!("{}", ps_json(&live));
        return 0;
    }
    if live.is_empty() {
        out!("no simulation is running");
        return 0;
    }
    out!(
        "{:<10} {:>8} {:<28} {:>9} {:>22}  FOLDER",
        "RUN ID",
        "PID",
        "SCENARIO",
        "PACE",
        "SIMULATED TIME"
    );
    for e in live {
        let t = e.tick as f64 * e.dt;
        let total = e.ticks as f64 * e.dt;
        out!(
            "{:<10} {:>8} {:<28} {:>9} {:>22}  {}",
            e.run_id,
            e.pid,
            e.scenario,
            e.pace,
            format!("{t:.1} / {total:.1} s"),
            e.out_dir
        );
    }
    0
}

/// `shoal ps --json`: how an outside program finds every running simulation (docs/protocol.md).
fn ps_json(live: &[registry::RunEntry]) -> serde_json::Value {
    let runs: Vec<serde_json::Value> = live
        .iter()
        .map(|e| {
            serde_json::json!({
                "run_id": e.run_id,
                "pid": e.pid,
                "scenario": e.scenario,
                "pace": e.pace,
                "protocol_version": e.protocol_version,
                "iceoryx2": {
                    "prefix": registry::iox_prefix(&e.run_id),
                    "root": format!("{}/", registry::iox_root(&e.run_id).display()),
                },
                "dt_s": e.dt,
                "ticks": e.ticks,
                "tick": e.tick,
                "out_dir": e.out_dir,
                "vehicles": e.vehicles,
            })
        })
        .collect();
    serde_json::json!({
        "protocol_version": shoal_protocol::PROTOCOL_VERSION,
        "runs": runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_become_a_fault_table() {
        let typed = r#"kind=bias target="AUV 4" channel=yaw value=5"#;
        let t = pairs_to_toml(typed).expect("pairs");
        assert_eq!(
            t,
            format!(
                "[[fault]]\nkind=\"bias\"\ntarget=\"AUV 4\"\nchannel=\"yaw\"\nvalue=5\n{TYPED}{typed}\n"
            )
        );
        assert_eq!(super::typed(&t), Some(typed));
        let quoted =
            pairs_to_toml(r#"kind="bias" target="AUV 4" channel="yaw" value=5.0 at_s=12.5"#)
                .expect("pairs");
        let doc: toml_edit::DocumentMut = quoted.parse().expect("valid TOML");
        assert!(doc.get("fault").is_some());
    }

    #[test]
    fn a_value_that_lost_its_quotes_gets_a_hint() {
        let e = pairs_to_toml("kind=bias target=AUV 4 channel=yaw value=5").unwrap_err();
        assert_eq!(
            e,
            "`4` in `kind=bias target=AUV 4 channel=yaw value=5` is not a key=value pair; a value \
             with a space needs quotes: target=\"AUV 4\""
        );
    }

    #[test]
    fn an_injected_fault_error_quotes_what_was_typed() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut live = LiveControl::new(Scenario::paper().expect("paper"), dir.path());
        let typed = r#"kind=bias target="USV 1" channel=heave value=1"#;
        let e = live
            .accept(&fault_text(typed).expect("pairs"), 100, 0.01)
            .unwrap_err();
        assert!(e.starts_with(&format!("`{typed}`: channel: ")), "{e}");
        assert!(!e.contains("inject:"), "{e}");
    }

    #[test]
    fn an_injected_bias_composes_with_a_scripted_one_on_the_same_channel() {
        // The README's example against the paper scenario's own AUV 4 yaw bias from 500 s on.
        let dir = tempfile::tempdir().expect("tmp");
        let mut live = LiveControl::new(Scenario::paper().expect("paper"), dir.path());
        let text = fault_text(r#"kind=bias target="AUV 4" channel=yaw value=5"#).expect("pairs");
        let added = live.accept(&text, 1824, 0.01).expect("composes");
        assert_eq!(added[0].at_s, 18.24, "the start time as it is written");
        // A ramp on that bias contradicts it.
        let ramp =
            fault_text(r#"kind=ramp of=bias target="AUV 4" channel=yaw value=2 until_s=700"#)
                .expect("pairs");
        let e = live.accept(&ramp, 1900, 0.01).unwrap_err();
        assert!(e.contains("sets the bias"), "{e}");
        // On a 60 s run the scenario's bias never fires, so nothing overlaps it.
        let mut short = Scenario::paper().expect("paper");
        short.clip_duration(60.0).expect("60 s");
        let mut live = LiveControl::new(short, dir.path());
        let ramp = fault_text(r#"kind=ramp of=bias target="AUV 4" channel=yaw value=2 until_s=50"#)
            .expect("pairs");
        live.accept(&ramp, 100, 0.01)
            .expect("the scenario's 500 s bias never fires");
    }

    #[test]
    fn injected_faults_start_at_the_boundary_and_land_in_the_resolved_scenario() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut live = LiveControl::new(Scenario::paper().expect("paper"), dir.path());
        let text =
            fault_text(r#"kind="bias" target="AUV 3" channel="yaw" value=5.0"#).expect("text");
        let added = live.accept(&text, 1234, 0.01).expect("valid");
        assert_eq!(added.len(), 1);
        assert_eq!(added[0].start_tick, 1234);
        let resolved =
            std::fs::read_to_string(dir.path().join("scenario.resolved.toml")).expect("written");
        let back = Scenario::from_toml_str(&resolved, "resolved").expect("reloads");
        let again = back.fault_schedule();
        assert_eq!(
            again.faults.last().map(|f| f.start_tick),
            Some(1234),
            "replay starts it at the same tick"
        );
        // A fault in the future keeps its time; an invalid one is refused and changes nothing.
        let later = live
            .accept(
                "[[fault]]\nat_s = 50.0\ntarget = 1\nkind = \"agent_crash\"\n",
                1300,
                0.01,
            )
            .expect("valid");
        assert_eq!(later[0].start_tick, 5000);
        assert!(
            live.accept(
                r#"[[fault]]
kind = "bias"
target = "USV 1"
channel = "heave"
value = 1.0
"#,
                1400,
                0.01
            )
            .is_err()
        );
    }
}
