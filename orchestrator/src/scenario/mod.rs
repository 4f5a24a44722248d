//! The scenario layer (docs/design.md §4.11, docs/scenario.md, the README): the typed schema of a scenario file, loading and
//! validation with one-line errors naming file, line and key, the embedded paper scenario, the
//! resolved-TOML round trip, `--faults`/`--seed`/`--duration`/`--set`, and the resolved fault
//! schedule that plant, channel and orchestrator share.
//!
//! Loading runs in four steps, each of which can only fail with a [`ScenarioError`]:
//! 1. a span-keeping `toml_edit` parse (syntax errors; later used to find keys' lines),
//! 2. a scan for non-finite numbers (rejected under any key),
//! 3. serde into the file form (`raw`: unknown keys and wrong types, with the `toml` crate's
//!    spans mapped back to key paths),
//! 4. `validate`: defaults filled in, every value and every cross-reference checked.
//!
//! The result, [`Scenario`], is what the engines use; `docs/scenario.md` is the user's reference.

mod error;
mod faults;
mod graph;
mod raw;
mod rules;
mod source;
mod summary;
mod types;
mod validate;

#[cfg(test)]
mod tests;

use std::path::Path;

use shoal_protocol::FaultSchedule;
use shoal_protocol::time::tick_count;

pub(crate) use error::ScenarioError;
pub use types::*;

pub(crate) use graph::channel_nodes;
use raw::{RawFaultsFile, RawScenario};
use rules::{MAX_TICKS, is_multiple, num};
use source::{Seg, Source};
use validate::clip_window;

/// The paper scenario (docs/design.md §4.11), what `shoal run` runs without a file.
pub(crate) const PAPER_TOML: &str = include_str!("../../scenarios/paper.toml");

/// The name by which commands know the embedded paper scenario ([`Scenario::load_named`]).
pub const PAPER: &str = "paper";

impl Scenario {
    /// Parses and validates a scenario. `origin` names the text in errors (normally its path);
    /// its file stem is the default `name`.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let src = Source::parse(origin, text)?;
        if let Some(e) = src.first_non_finite() {
            return Err(e);
        }
        let raw: RawScenario = toml::from_str(text).map_err(|e| src.de_error(&e))?;
        let default_name = Path::new(origin)
            .file_stem()
            .and_then(|s| s.to_str())
            .filter(|s| !s.is_empty())
            .unwrap_or("scenario");
        validate::scenario(raw, &src, default_name)
    }

    /// Reads and validates a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = read(path, &origin)?;
        Scenario::from_toml_str(&text, &origin)
    }

    /// A scenario as a command names it (`shoal run`, `shoal check`, `shoal sweep`): a path
    /// that exists is that file, even one called `paper`, so that a file the user made is never
    /// shadowed; otherwise [`PAPER`] is the embedded paper scenario; anything else is read as a
    /// file and fails as [`Scenario::load`] does.
    pub fn load_named(name: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let path = name.as_ref();
        if !path.exists() && path == Path::new(PAPER) {
            return Scenario::paper();
        }
        Scenario::load(path)
    }

    /// The embedded paper scenario. It cannot fail unless `orchestrator/scenarios/paper.toml`
    /// was broken at build time, which a unit test rules out.
    pub fn paper() -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(PAPER_TOML, "paper.toml")
    }

    /// `scenario.resolved.toml`: every default written out; [`Scenario::from_toml_str`] on it
    /// gives back an equal scenario. Vehicles appear in id order, fault targets as ids.
    pub fn to_resolved_toml(&self) -> String {
        let header = format!(
            "# Resolved scenario {:?}: every default filled in.\n# `shoal run` on this file reproduces the run.\n\n",
            self.name
        );
        match toml::to_string(&RawScenario::from_resolved(self)) {
            Ok(body) => header + &body,
            // Only a scenario mutated past validation (a seed above i64::MAX) gets here; the
            // comment makes the file fail to load rather than replay something else.
            Err(e) => format!("# the resolved scenario could not be written: {e}\n"),
        }
    }

    /// Merges a `--faults FILE` (only `[[fault]]` entries) into the scenario, checked like the
    /// scenario's own faults and against them; errors name that file. On error the scenario is
    /// unchanged.
    pub fn merge_faults_file(&mut self, path: impl AsRef<Path>) -> Result<(), ScenarioError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = read(path, &origin)?;
        self.merge_faults_str(&text, &origin)
    }

    /// [`Scenario::merge_faults_file`] on text; `origin` names it in errors.
    pub(crate) fn merge_faults_str(
        &mut self,
        text: &str,
        origin: &str,
    ) -> Result<(), ScenarioError> {
        self.merge(text, origin, false)
    }

    /// Faults injected into a run of this scenario (`shoal inject`): checked like
    /// [`Scenario::merge_faults_str`], but against the faults that can still fire in the run.
    pub(crate) fn merge_live_faults(
        &mut self,
        text: &str,
        origin: &str,
    ) -> Result<(), ScenarioError> {
        self.merge(text, origin, true)
    }

    fn merge(&mut self, text: &str, origin: &str, live: bool) -> Result<(), ScenarioError> {
        let src = Source::parse(origin, text)?;
        if let Some(e) = src.first_non_finite() {
            return Err(e);
        }
        let others: Vec<&str> = src
            .top_level_keys()
            .into_iter()
            .filter(|k| *k != "fault")
            .collect();
        if others.contains(&"vehicle") {
            let listed: Vec<String> = others.iter().map(|k| format!("`{k}`")).collect();
            return Err(src.err(
                &source::KeyPath::root().key(others[0]),
                format!(
                    "this is a whole scenario (it has {}), but only a file of [[fault]] entries can be \
                     merged; run it as the scenario, or copy its [[fault]] entries into a file of their own",
                    listed.join(", ")
                ),
            ));
        }
        let raw: RawFaultsFile = toml::from_str(text).map_err(|e| src.de_error(&e))?;
        let new = faults::resolve(&src, &raw.fault, self, " of the scenario", live)?;
        self.faults.extend(new);
        Ok(())
    }

    /// `--seed N`. TOML integers are signed, so the resolved file can hold at most `i64::MAX`.
    pub fn set_seed(&mut self, seed: u64) -> Result<(), ScenarioError> {
        if i64::try_from(seed).is_err() {
            return Err(ScenarioError::argument(
                "--seed",
                format!("must be at most {} (got {seed})", i64::MAX),
            ));
        }
        self.seed = seed;
        Ok(())
    }

    /// `--duration S` (the README): the run ends at S; the metrics window is clipped to [0, S]
    /// (replaced by [0, S] if that leaves it empty); faults from S on never fire. Returns the
    /// notes to print about what changed. S must still be a positive multiple of dt.
    pub fn clip_duration(&mut self, s: f64) -> Result<Vec<String>, ScenarioError> {
        let dt = self.dt_s;
        if !(s.is_finite() && s > 0.0) {
            return Err(ScenarioError::argument(
                "--duration",
                format!("must be a positive number of seconds (got {})", num(s)),
            ));
        }
        if !is_multiple(s, dt) {
            return Err(ScenarioError::argument(
                "--duration",
                format!("must be a multiple of dt_s = {} (got {})", num(dt), num(s)),
            ));
        }
        if s / dt > MAX_TICKS {
            return Err(ScenarioError::argument(
                "--duration",
                format!(
                    "is too long: more than {} ticks (got {})",
                    num(MAX_TICKS),
                    num(s)
                ),
            ));
        }
        let mut notes = Vec::new();
        let old = self.metrics.window_s;
        let (window, replaced) = clip_window(old, s);
        if replaced {
            notes.push(format!(
                "metrics window [{}, {}] s lies outside the {} s run; using [0, {}] s",
                num(old[0]),
                num(old[1]),
                num(s),
                num(s)
            ));
        } else if window != old {
            notes.push(format!(
                "metrics window [{}, {}] s clipped to [{}, {}] s",
                num(old[0]),
                num(old[1]),
                num(window[0]),
                num(window[1])
            ));
        }
        self.metrics.window_s = window;
        self.duration_s = s;
        for (i, f) in self.faults.iter().enumerate() {
            if !faults::fires(f, self) {
                notes.push(format!(
                    "fault[{i}] ({} at {} s) is after the end and never fires",
                    f.action.kind_name(),
                    num(f.at_s)
                ));
            }
        }
        Ok(notes)
    }

    /// `--set KEY=VALUE` (sweeps): this scenario with one key replaced and everything checked
    /// again. KEY is a path as in error messages (`control.k`, `vehicle[2].spread_m`, where
    /// `vehicle[i]` is the vehicle with id i + 1); VALUE is a TOML value, or else a string.
    pub fn with_set(&self, key: &str, value: &str) -> Result<Scenario, ScenarioError> {
        self.with_sets(&[(key, value)])
    }

    /// Several `--set KEY=VALUE`s at once, checked once all are in: settings that are only valid
    /// together (a heartbeat above the default neighbour timeout with a longer timeout) are
    /// accepted in any order. An error quotes the `--set` of the key it is about (all of them
    /// when it is about another key).
    pub fn with_sets<K: AsRef<str>, V: AsRef<str>>(
        &self,
        sets: &[(K, V)],
    ) -> Result<Scenario, ScenarioError> {
        let quoted = |key: &str, value: &str| format!("--set {key}={value}");
        let all = sets
            .iter()
            .map(|(k, v)| quoted(k.as_ref(), v.as_ref()))
            .collect::<Vec<_>>()
            .join(" ");
        let mut doc: toml_edit::DocumentMut = self
            .to_resolved_toml()
            .parse()
            .map_err(|e| ScenarioError::argument(&all, e))?;
        for (key, value) in sets {
            let (key, value) = (key.as_ref(), value.as_ref());
            let option = quoted(key, value);
            let segs = parse_key(key).ok_or_else(|| {
                ScenarioError::argument(
                    &option,
                    "KEY must be a dotted path such as control.k or vehicle[0].spread_m",
                )
            })?;
            let parsed: toml_edit::Value = value
                .parse()
                .unwrap_or_else(|_| toml_edit::Value::from(value));
            set_path(doc.as_table_mut(), &segs, parsed)
                .map_err(|e| ScenarioError::argument(&option, e))?;
        }
        Scenario::from_toml_str(&doc.to_string(), &format!("{}.toml", self.name)).map_err(|e| {
            match e {
                ScenarioError::Invalid { key, message, .. } => {
                    let option = sets
                        .iter()
                        .rev()
                        .find(|(k, _)| k.as_ref() == key)
                        .map_or_else(|| all.clone(), |(k, v)| quoted(k.as_ref(), v.as_ref()));
                    ScenarioError::argument(&option, format!("{key}: {message}"))
                }
                other => other,
            }
        })
    }

    /// What `shoal check` prints.
    pub fn summary(&self) -> String {
        summary::summary(self)
    }

    /// K = duration / dt; ticks k = 0..K−1 are simulated, states are known at t_0..t_K.
    pub fn ticks(&self) -> u64 {
        tick_count(self.duration_s, self.dt_s)
    }

    /// The daftc vehicles (graph nodes besides the leader, the `followers` of metrics).
    pub fn followers(&self) -> impl Iterator<Item = &Vehicle> {
        self.vehicles.iter().filter(|v| v.is_daftc())
    }

    /// `[control]` with this vehicle's `[vehicle.control]` keys applied.
    pub(crate) fn vehicle_control(&self, v: &Vehicle) -> Control {
        v.control.apply(&self.control)
    }

    /// `[trigger]` with this vehicle's `[vehicle.trigger]` keys applied.
    pub(crate) fn vehicle_trigger(&self, v: &Vehicle) -> Trigger {
        v.trigger.apply(&self.trigger)
    }

    /// Every fault with its tick window (targets as ids, channels as native τ indices); faults
    /// that would start at or after the end of the run are left out, `index` is the position in
    /// [`Scenario::faults`].
    pub(crate) fn fault_schedule(&self) -> FaultSchedule {
        faults::schedule(self.faults.iter(), self)
    }
}

fn read(path: &Path, origin: &str) -> Result<String, ScenarioError> {
    std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
        file: error::one_line(origin),
        source,
    })
}

/// `a.b[2].c` → segments; `None` if malformed.
fn parse_key(key: &str) -> Option<Vec<Seg>> {
    let mut segs = Vec::new();
    for part in key.split('.') {
        let (name, mut rest) = part.split_once('[').map_or((part, ""), |(n, r)| (n, r));
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return None;
        }
        segs.push(Seg::Key(name.to_string()));
        while !rest.is_empty() {
            let (index, after) = rest.split_once(']')?;
            segs.push(Seg::Index(index.parse().ok()?));
            rest = match after {
                "" => "",
                a => a.strip_prefix('[')?,
            };
        }
    }
    Some(segs)
}

/// Sets `value` at `segs` (starting with a key) below `table`, creating tables on the way.
fn set_path(
    table: &mut dyn toml_edit::TableLike,
    segs: &[Seg],
    value: toml_edit::Value,
) -> Result<(), String> {
    let Some((Seg::Key(k), rest)) = segs.split_first() else {
        return Err("KEY must start with a key name".into());
    };
    match rest.split_first() {
        None => {
            table.insert(k, toml_edit::Item::Value(value));
            Ok(())
        }
        Some((Seg::Index(i), after)) => {
            let item = table
                .get_mut(k)
                .ok_or_else(|| format!("{k} is not in the scenario"))?;
            match item {
                toml_edit::Item::ArrayOfTables(a) => {
                    let n = a.len();
                    let t = a
                        .get_mut(*i)
                        .ok_or_else(|| format!("{k}[{i}] does not exist ({n} entries)"))?;
                    if after.is_empty() {
                        return Err(format!("{k}[{i}] is a table; set one of its keys"));
                    }
                    set_path(t, after, value)
                }
                toml_edit::Item::Value(toml_edit::Value::Array(a)) if after.is_empty() => {
                    let n = a.len();
                    if *i >= n {
                        return Err(format!("{k}[{i}] does not exist ({n} entries)"));
                    }
                    a.replace(*i, value);
                    Ok(())
                }
                _ => Err(format!("{k} is not a list")),
            }
        }
        Some((Seg::Key(_), _)) => {
            if table.get(k).is_none() {
                table.insert(k, toml_edit::Item::Table(toml_edit::Table::new()));
            }
            let sub = table
                .get_mut(k)
                .and_then(|i| i.as_table_like_mut())
                .ok_or_else(|| format!("{k} is not a table"))?;
            set_path(sub, rest, value)
        }
    }
}
