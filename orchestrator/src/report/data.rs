//! Reading a run folder (docs/design.md §7) into what the figures and the page need: `metrics.json`,
//! `scenario.resolved.toml`, the columns of `trajectory.csv` that are plotted, and the trigger and
//! fault rows of `events.csv`. Every failure is a [`ReportError`] naming the file (and line).
//!
//! Columns are found by header name, not position, so a column added to the CSV later does not
//! break the report; only the plotted columns are parsed, which is most of the cost on a big run.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::metrics::Metrics;
use crate::scenario::Scenario;

use super::ReportError;

/// Slots of a parsed trajectory row.
pub(crate) const T: usize = 0;
pub(crate) const X: usize = 1;
pub(crate) const Y: usize = 2;
pub(crate) const Z: usize = 3;
pub(crate) const THETA: usize = 4;
pub(crate) const PSI: usize = 5;
const U: usize = 6;
const V: usize = 7;
const W: usize = 8;
/// τ in the full layout X, Y, Z, K, M, N: `TAU + i`.
pub(crate) const TAU: usize = 9;
pub(crate) const ERR: usize = 15;
/// λ̂ in the full layout: `LAMBDA + i`.
pub(crate) const LAMBDA: usize = 16;
pub(crate) const W_HAT: usize = 22;
/// b̂ in the full layout: `BHAT + i`.
pub(crate) const BHAT: usize = 23;
/// ‖(u, v, w)‖, computed.
pub(crate) const SPEED: usize = 29;
pub(crate) const SLOTS: usize = 30;

/// Full-layout channel suffixes of the CSV columns.
pub(crate) const DOF_SUFFIX: [&str; 6] = ["X", "Y", "Z", "K", "M", "N"];

/// The CSV column of each parsed slot (SPEED has none).
fn column_slots() -> Vec<(String, usize)> {
    let mut cols: Vec<(String, usize)> = [
        ("t", T),
        ("x", X),
        ("y", Y),
        ("z", Z),
        ("theta", THETA),
        ("psi", PSI),
        ("u", U),
        ("v", V),
        ("w", W),
        ("err_m", ERR),
        ("w_hat_norm", W_HAT),
    ]
    .iter()
    .map(|(n, s)| (n.to_string(), *s))
    .collect();
    for (i, d) in DOF_SUFFIX.iter().enumerate() {
        cols.push((format!("tau_{d}"), TAU + i));
        cols.push((format!("lambda_{d}"), LAMBDA + i));
        cols.push((format!("bhat_{d}"), BHAT + i));
    }
    cols
}

/// One row: the slots above; NaN where the cell is empty.
pub(crate) type Row = [f64; SLOTS];

/// Every recorded row of one node, in file order.
#[derive(Debug, Clone, Default)]
pub(crate) struct NodeSeries {
    pub id: u32,
    pub rows: Vec<Row>,
}

impl NodeSeries {
    /// (t, value of `slot`) for the finite values.
    pub(crate) fn points(&self, slot: usize) -> Vec<(f64, f64)> {
        self.rows
            .iter()
            .map(|r| (r[T], r[slot]))
            .filter(|(t, v)| t.is_finite() && v.is_finite())
            .collect()
    }

    /// Whether `slot` has any value (a USV has no τ_Z, the leader no error).
    pub(crate) fn has(&self, slot: usize) -> bool {
        self.rows.iter().any(|r| r[slot].is_finite())
    }

    /// The row recorded nearest to `t`.
    pub(crate) fn at(&self, t: f64) -> Option<&Row> {
        let i = self.rows.partition_point(|r| r[T] < t);
        let after = self.rows.get(i);
        let before = i.checked_sub(1).and_then(|j| self.rows.get(j));
        match (before, after) {
            (Some(b), Some(a)) => Some(if (t - b[T]).abs() <= (a[T] - t).abs() {
                b
            } else {
                a
            }),
            (b, a) => b.or(a),
        }
    }
}

/// `trajectory.csv`, by node id (the leader, 0, first).
#[derive(Debug, Clone, Default)]
pub(crate) struct Trajectory {
    pub nodes: Vec<NodeSeries>,
    pub rows: usize,
}

impl Trajectory {
    pub(crate) fn node(&self, id: u32) -> Option<&NodeSeries> {
        self.nodes.iter().find(|n| n.id == id)
    }

    pub(crate) fn t_range(&self) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for n in &self.nodes {
            if let (Some(a), Some(b)) = (n.rows.first(), n.rows.last()) {
                lo = lo.min(a[T]);
                hi = hi.max(b[T]);
            }
        }
        if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (0.0, 1.0)
        }
    }
}

/// A fault_start or fault_end row.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FaultRow {
    pub t: f64,
    pub start: bool,
    pub node: Option<u32>,
    pub detail: String,
}

/// What the report uses of `events.csv`.
#[derive(Debug, Clone, Default)]
pub(crate) struct Events {
    /// Trigger times of every node that triggered (the leader's broadcasts under 0).
    pub triggers: BTreeMap<u32, Vec<f64>>,
    pub faults: Vec<FaultRow>,
    /// Rows per kind.
    pub kinds: BTreeMap<String, u64>,
}

/// The whole run folder.
#[derive(Debug, Clone)]
pub(crate) struct RunData {
    pub dir: PathBuf,
    pub metrics: Metrics,
    pub scenario: Scenario,
    /// `shoal check`'s text of the resolved scenario.
    pub scenario_summary: String,
    pub trajectory: Trajectory,
    pub events: Events,
    /// Files of a partial run that could not be read (the page says so and draws without them).
    pub unreadable: Vec<String>,
}

fn missing_or_io(path: &Path, err: std::io::Error) -> ReportError {
    if err.kind() == std::io::ErrorKind::NotFound {
        ReportError::Missing {
            path: path.to_path_buf(),
        }
    } else {
        ReportError::Io {
            path: path.to_path_buf(),
            err,
        }
    }
}

/// A run folder's files are regular files; a device in their place (`/dev/full` for a full-disk
/// test, `/dev/zero`) would be read forever.
fn regular(path: &Path) -> Result<(), ReportError> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => Err(ReportError::Io {
            path: path.to_path_buf(),
            err: std::io::Error::other("not a regular file"),
        }),
        Ok(_) => Ok(()),
        Err(e) => Err(missing_or_io(path, e)),
    }
}

fn read_text(path: &Path) -> Result<String, ReportError> {
    regular(path)?;
    std::fs::read_to_string(path).map_err(|e| missing_or_io(path, e))
}

fn open(path: &Path) -> Result<BufReader<File>, ReportError> {
    regular(path)?;
    File::open(path)
        .map(|f| BufReader::with_capacity(1 << 20, f))
        .map_err(|e| missing_or_io(path, e))
}

impl RunData {
    /// Read every file of the run folder `dir`.
    pub(crate) fn load(dir: &Path) -> Result<Self, ReportError> {
        if !dir.is_dir() {
            return Err(ReportError::NotADir {
                path: dir.to_path_buf(),
            });
        }
        let metrics_path = dir.join("metrics.json");
        let metrics: Metrics =
            serde_json::from_str(&read_text(&metrics_path)?).map_err(|e| ReportError::Parse {
                path: metrics_path.clone(),
                msg: e.to_string(),
            })?;
        let scenario_path = dir.join("scenario.resolved.toml");
        let text = read_text(&scenario_path)?;
        let scenario = Scenario::from_toml_str(&text, &scenario_path.display().to_string())
            .map_err(|e| ReportError::Scenario {
                msg: e.to_string().lines().next().unwrap_or_default().to_string(),
            })?;
        let scenario_summary = scenario.summary();
        let trajectory = read_trajectory(&dir.join("trajectory.csv"))?;
        let mut unreadable = Vec::new();
        // A run stopped by a full disk may have lost its events; draw what there is.
        let events = match read_events(&dir.join("events.csv")) {
            Ok(e) => e,
            Err(e) if !metrics.complete => {
                unreadable.push(e.to_string());
                Events::default()
            }
            Err(e) => return Err(e),
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            metrics,
            scenario,
            scenario_summary,
            trajectory,
            events,
            unreadable,
        })
    }
}

fn csv_error(path: &Path, line: usize, msg: impl Into<String>) -> ReportError {
    ReportError::Csv {
        path: path.to_path_buf(),
        line,
        msg: msg.into(),
    }
}

/// An empty cell is NaN (a DOF the vehicle lacks, the leader's error).
fn cell(s: &str) -> Option<f64> {
    if s.is_empty() {
        Some(f64::NAN)
    } else {
        s.parse::<f64>().ok()
    }
}

/// Ids above this are treated as garbage rather than grown into a huge lookup table.
const MAX_ID: u32 = 1 << 20;

pub(crate) fn read_trajectory(path: &Path) -> Result<Trajectory, ReportError> {
    let mut reader = open(path)?;
    let mut line = String::with_capacity(1024);
    let read = |reader: &mut BufReader<File>, line: &mut String| {
        line.clear();
        reader.read_line(line).map_err(|err| ReportError::Io {
            path: path.to_path_buf(),
            err,
        })
    };
    if read(&mut reader, &mut line)? == 0 {
        return Err(csv_error(path, 1, "empty file, expected a header"));
    }
    let header: Vec<String> = line.trim_end().split(',').map(String::from).collect();
    let id_col = header
        .iter()
        .position(|h| h == "id")
        .ok_or_else(|| csv_error(path, 1, "no column `id`"))?;
    // slot of each CSV column, if it is parsed.
    let mut slot_of: Vec<Option<usize>> = vec![None; header.len()];
    for (name, slot) in column_slots() {
        let col = header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| csv_error(path, 1, format!("no column `{name}`")))?;
        slot_of[col] = Some(slot);
    }
    let width = header.len();

    let mut index_of: Vec<Option<usize>> = Vec::new();
    let mut nodes: Vec<NodeSeries> = Vec::new();
    let mut rows = 0usize;
    let mut lineno = 1usize;
    loop {
        if read(&mut reader, &mut line)? == 0 {
            break;
        }
        lineno += 1;
        let text = line.trim_end_matches(['\n', '\r']);
        if text.is_empty() {
            continue;
        }
        let mut row: Row = [f64::NAN; SLOTS];
        let mut id: Option<u32> = None;
        let mut n = 0usize;
        for (col, field) in text.split(',').enumerate() {
            n += 1;
            if col == id_col {
                id = field.parse::<u32>().ok().filter(|&i| i < MAX_ID);
                if id.is_none() {
                    return Err(csv_error(
                        path,
                        lineno,
                        format!("id {field:?} is not a node id"),
                    ));
                }
            } else if let Some(Some(slot)) = slot_of.get(col) {
                row[*slot] = cell(field).ok_or_else(|| {
                    csv_error(
                        path,
                        lineno,
                        format!("column `{}`: {field:?} is not a number", header[col]),
                    )
                })?;
            }
        }
        if n != width {
            return Err(csv_error(
                path,
                lineno,
                format!("{n} cells, the header has {width}"),
            ));
        }
        let Some(id) = id else {
            return Err(csv_error(path, lineno, "no id"));
        };
        if !row[T].is_finite() {
            return Err(csv_error(path, lineno, "t is empty"));
        }
        row[SPEED] = (row[U] * row[U] + row[V] * row[V] + row[W] * row[W]).sqrt();
        let idx = id as usize;
        if index_of.len() <= idx {
            index_of.resize(idx + 1, None);
        }
        let i = match index_of[idx] {
            Some(i) => i,
            None => {
                nodes.push(NodeSeries {
                    id,
                    rows: Vec::new(),
                });
                index_of[idx] = Some(nodes.len() - 1);
                nodes.len() - 1
            }
        };
        nodes[i].rows.push(row);
        rows += 1;
    }
    if rows == 0 {
        return Err(csv_error(path, lineno, "no rows after the header"));
    }
    nodes.sort_by_key(|n| n.id);
    Ok(Trajectory { nodes, rows })
}

pub(crate) fn read_events(path: &Path) -> Result<Events, ReportError> {
    let mut reader = open(path)?;
    let mut line = String::with_capacity(256);
    let mut events = Events::default();
    let mut lineno = 0usize;
    loop {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|err| ReportError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        if n == 0 {
            break;
        }
        lineno += 1;
        let text = line.trim_end_matches(['\n', '\r']);
        if lineno == 1 {
            if !text.starts_with("t,kind,node") {
                return Err(csv_error(
                    path,
                    1,
                    "header does not start with `t,kind,node`",
                ));
            }
            continue;
        }
        if text.is_empty() {
            continue;
        }
        // detail is the last column and may hold commas (quoted), so split the first nine only.
        let f: Vec<&str> = text.splitn(10, ',').collect();
        if f.len() < 10 {
            return Err(csv_error(
                path,
                lineno,
                format!("{} cells, expected 10", f.len()),
            ));
        }
        let kind = f[1];
        *events.kinds.entry(kind.to_string()).or_default() += 1;
        let is_fault = kind == "fault_start" || kind == "fault_end";
        if kind != "trigger" && !is_fault {
            continue;
        }
        let t = f[0]
            .parse::<f64>()
            .ok()
            .filter(|t| t.is_finite())
            .ok_or_else(|| csv_error(path, lineno, format!("t {:?} is not a number", f[0])))?;
        let node = if f[2].is_empty() {
            None
        } else {
            Some(f[2].parse::<u32>().map_err(|_| {
                csv_error(path, lineno, format!("node {:?} is not a node id", f[2]))
            })?)
        };
        if is_fault {
            events.faults.push(FaultRow {
                t,
                start: kind == "fault_start",
                node,
                detail: f[9].trim_matches('"').replace("\"\"", "\""),
            });
        } else if let Some(node) = node {
            events.triggers.entry(node).or_default().push(t);
        } else {
            return Err(csv_error(path, lineno, "trigger without a node"));
        }
    }
    if lineno == 0 {
        return Err(csv_error(path, 1, "empty file, expected a header"));
    }
    Ok(events)
}
