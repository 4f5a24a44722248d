//! `trajectory.csv` and `events.csv`: one row per vehicle every `record_every` ticks (the leader
//! as its reference, full layout, body velocity), and every event of every tick, in the fixed
//! kind order the recorder sorts them into. Numbers print in Rust's shortest round-trip form.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use shoal_protocol::TELEMETRY_NONE;
use shoal_protocol::time::tick_time;

use super::{Sink, TickView};

const TRAJECTORY_HEADER: &str = "t,id,x,y,z,phi,theta,psi,u,v,w,p,q,r,\
tau_X,tau_Y,tau_Z,tau_K,tau_M,tau_N,tauact_X,tauact_Y,tauact_Z,tauact_K,tauact_M,tauact_N,\
err_m,sigma,lambda_X,lambda_Y,lambda_Z,lambda_K,lambda_M,lambda_N,w_hat_norm,\
bhat_X,bhat_Y,bhat_Z,bhat_K,bhat_M,bhat_N";
const EVENTS_HEADER: &str = "t,kind,node,from,to,seq,sent_t,arrival_t,value,detail";

/// The two CSV files of a run folder.
pub(crate) struct Csv {
    trajectory: BufWriter<File>,
    events: BufWriter<File>,
    /// The two files' paths, for errors.
    trajectory_path: PathBuf,
    events_path: PathBuf,
    record_every: u64,
    dt: f64,
    /// Reused for every row.
    line: String,
}

/// An I/O error with the file it happened on ("…/events.csv: No space left on device").
fn at(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

fn push_f64(line: &mut String, v: f64) {
    let _ = write!(line, ",{v}");
}

fn push_opt(line: &mut String, v: Option<f64>) {
    match v {
        Some(v) => push_f64(line, v),
        None => line.push(','),
    }
}

impl Csv {
    /// Create both files in `dir` and write their headers.
    pub(crate) fn create(dir: &Path, record_every: u64, dt: f64) -> io::Result<Self> {
        let trajectory_path = dir.join("trajectory.csv");
        let events_path = dir.join("events.csv");
        let open = |p: &Path| File::create(p).map_err(|e| at(p, e));
        let mut trajectory = BufWriter::with_capacity(1 << 20, open(&trajectory_path)?);
        let mut events = BufWriter::with_capacity(1 << 20, open(&events_path)?);
        writeln!(trajectory, "{TRAJECTORY_HEADER}").map_err(|e| at(&trajectory_path, e))?;
        writeln!(events, "{EVENTS_HEADER}").map_err(|e| at(&events_path, e))?;
        Ok(Self {
            trajectory,
            events,
            trajectory_path,
            events_path,
            record_every: record_every.max(1),
            dt,
            line: String::with_capacity(1024),
        })
    }

    fn rows(&mut self, view: &TickView<'_>) -> io::Result<()> {
        let t = tick_time(view.k, self.dt);
        let line = &mut self.line;
        line.clear();
        // The leader: its 6-DOF reference, no actuators.
        let _ = write!(line, "{t:.6},0");
        for v in view
            .leader
            .eta
            .iter()
            .chain(view.leader.body_velocity().iter())
        {
            push_f64(line, *v);
        }
        line.push_str(&",".repeat(27));
        line.push('\n');
        for ((member, rec), err) in view.vehicles.iter().zip(view.records).zip(view.errors) {
            let full = member.kind.full_index();
            let _ = write!(line, "{t:.6},{}", member.id);
            let eta = member.kind.native_to_full(&rec.state.eta);
            let nu = member.kind.native_to_full(&rec.state.nu);
            for v in eta.iter().chain(nu.iter()) {
                push_f64(line, *v);
            }
            let scatter = |native: &[f64; 6]| -> [Option<f64>; 6] {
                let mut out = [None; 6];
                for (i, &f) in full.iter().enumerate() {
                    out[f] = Some(native[i]);
                }
                out
            };
            for v in scatter(&rec.tau).into_iter().chain(scatter(&rec.tau_act)) {
                push_opt(line, v);
            }
            push_opt(line, *err);
            let daftc = rec.telemetry.kind != TELEMETRY_NONE;
            push_opt(line, daftc.then_some(rec.telemetry.sigma));
            for v in scatter(&rec.telemetry.lambda_hat) {
                push_opt(line, v.filter(|_| daftc));
            }
            push_opt(line, daftc.then_some(rec.telemetry.w_hat_norm));
            for v in scatter(&rec.telemetry.bhat) {
                push_opt(line, v.filter(|_| daftc));
            }
            line.push('\n');
        }
        self.trajectory
            .write_all(line.as_bytes())
            .map_err(|e| at(&self.trajectory_path, e))
    }

    fn events(&mut self, view: &TickView<'_>) -> io::Result<()> {
        let line = &mut self.line;
        line.clear();
        for e in view.events {
            let t = tick_time(e.tick, self.dt);
            let kind = e.kind().map_or("unknown", |k| k.as_str());
            let _ = write!(line, "{t:.6},{kind},");
            let int = |line: &mut String, v: i64| {
                if v >= 0 {
                    let _ = write!(line, "{v}");
                }
                line.push(',');
            };
            int(line, e.node as i64);
            int(line, e.from as i64);
            int(line, e.to as i64);
            int(line, e.seq);
            for v in [e.sent_t, e.arrival_t, e.value] {
                if v.is_finite() {
                    let _ = write!(line, "{v}");
                }
                line.push(',');
            }
            let detail = e.detail_str();
            if detail.contains(',') || detail.contains('"') {
                let _ = write!(line, "\"{}\"", detail.replace('"', "\"\""));
            } else {
                line.push_str(detail);
            }
            line.push('\n');
        }
        self.events
            .write_all(line.as_bytes())
            .map_err(|e| at(&self.events_path, e))
    }
}

impl Sink for Csv {
    fn tick(&mut self, view: &TickView<'_>) -> io::Result<()> {
        // The last row (t_K) is always written; before it, every `record_every` ticks.
        if view.last || view.k.is_multiple_of(self.record_every) {
            self.rows(view)?;
        }
        self.events(view)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.trajectory
            .flush()
            .map_err(|e| at(&self.trajectory_path, e))?;
        self.events.flush().map_err(|e| at(&self.events_path, e))
    }
}
