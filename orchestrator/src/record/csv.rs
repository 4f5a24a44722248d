//! `trajectory.csv` and `events.csv`: one row per vehicle every `record_every` ticks (the leader
//! as its reference, full layout, body velocity), and every event of every tick, in the fixed
//! kind order the recorder sorts them into. Numbers print in Rust's shortest round-trip form
//! (`{}` of an f64), with zmij generating the digits: the same bytes for a third to a half the cost,
//! and formatting numbers was nearly half of the recorder thread's time (perf, paper run).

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
    /// `t` of the last tick formatted, with `{t:.6}`: every row and event of a tick starts with it.
    time: Option<(u64, String)>,
}

/// An I/O error with the file it happened on ("…/events.csv: No space left on device").
fn at(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Whether zmij's digits could differ from std's. Both take the shortest digits that read back
/// as `v` and, of several, the closest; they differ only on a tie (`v` exactly halfway between
/// two candidates: std rounds up, zmij to even) and possibly on a candidate that sits exactly on
/// the edge of `v`'s rounding interval. Either needs a number whose exact decimal expansion has
/// at most 18 significant digits, or an integer: `m · 2^e` with `m` odd is that iff `e ≥ 0` or
/// `m · 5^-e < 10^18`. A trace's values almost never are; those that are go to std.
fn short_exact(v: f64) -> bool {
    let bits = v.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1 << 52) - 1);
    let (m, e) = if biased == 0 {
        (fraction, -1074)
    } else {
        (fraction | 1 << 52, biased - 1075)
    };
    if m == 0 {
        return true;
    }
    let zeros = m.trailing_zeros();
    let (m, e) = (m >> zeros, e + zeros as i32);
    if e >= 0 {
        return true;
    }
    let k = e.unsigned_abs();
    k <= 25 && u128::from(m) * 5u128.pow(k) < 10u128.pow(18)
}

/// Exactly what `write!(out, "{v}")` writes: the shortest digits that read back as `v`, in
/// positional notation ("0.0000001", "12340000000000000", "-0", "NaN", "inf"). zmij writes
/// "1.0", "1e-7" and "1.234e+16", so its output is re-laid out here.
fn push_display(out: &mut String, v: f64) {
    if !v.is_finite() || short_exact(v) {
        let _ = write!(out, "{v}");
        return;
    }
    let mut buf = zmij::Buffer::new();
    let s = buf.format_finite(v);
    let (sign, s) = match s.strip_prefix('-') {
        Some(rest) => ("-", rest),
        None => ("", s),
    };
    out.push_str(sign);
    let (mantissa, exp) = match s.split_once('e') {
        Some((m, e)) => (m, e.trim_start_matches('+').parse::<i32>().unwrap_or(0)),
        None => (s, 0),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    if exp == 0 {
        // The common case: positional already, only the ".0" of an integer to drop.
        out.push_str(int);
        if frac != "0" && !frac.is_empty() {
            out.push('.');
            out.push_str(frac);
        }
        return;
    }
    // Every significant digit, and where the point goes among them.
    let digits = format!("{int}{frac}");
    let lead = digits.len() - digits.trim_start_matches('0').len();
    let digits = digits.trim_matches('0');
    let point = int.len() as i32 + exp - lead as i32;
    if digits.is_empty() {
        out.push('0');
    } else if point <= 0 {
        out.push_str("0.");
        out.extend(std::iter::repeat_n('0', point.unsigned_abs() as usize));
        out.push_str(digits);
    } else if point as usize >= digits.len() {
        out.push_str(digits);
        out.extend(std::iter::repeat_n('0', point as usize - digits.len()));
    } else {
        out.push_str(&digits[..point as usize]);
        out.push('.');
        out.push_str(&digits[point as usize..]);
    }
}

fn push_f64(line: &mut String, v: f64) {
    line.push(',');
    push_display(line, v);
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
            time: None,
        })
    }

    /// Tick k's time as every row prints it.
    fn time(time: &mut Option<(u64, String)>, k: u64, dt: f64) -> &str {
        if time.as_ref().is_none_or(|(tk, _)| *tk != k) {
            *time = Some((k, format!("{:.6}", tick_time(k, dt))));
        }
        time.as_ref().map_or("", |(_, s)| s.as_str())
    }

    fn rows(&mut self, view: &TickView<'_>) -> io::Result<()> {
        let t = Self::time(&mut self.time, view.k, self.dt);
        let line = &mut self.line;
        line.clear();
        // The leader: its 6-DOF reference, no actuators.
        let _ = write!(line, "{t},0");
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
            let _ = write!(line, "{t},{}", member.id);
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
            let t = Self::time(&mut self.time, e.tick, self.dt);
            let kind = e.kind().map_or("unknown", |k| k.as_str());
            let _ = write!(line, "{t},{kind},");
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
                    push_display(line, v);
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

#[cfg(test)]
mod tests {
    use super::push_display;

    fn display(v: f64) -> String {
        let mut s = String::new();
        push_display(&mut s, v);
        s
    }

    /// splitmix64: a fixed stream of bit patterns, the same on every machine.
    fn stream(mut state: u64) -> impl Iterator<Item = u64> {
        std::iter::from_fn(move || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            Some(z ^ (z >> 31))
        })
    }

    /// The bytes of `{}` for the edges of the layout (integers, the exponent's both signs,
    /// subnormals, the extremes, signed zero, the non-finite) and for random values: any f64
    /// bit pattern, and values of a trace's magnitudes (1e-9 … 1e6, a few digits or all 17).
    #[test]
    fn numbers_print_as_display_does() {
        let edges = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            0.3,
            1e-7,
            1.5e-7,
            -3.25e-10,
            123_456.0,
            1e15,
            1e16,
            1.234e16,
            9.999e15,
            1e21,
            1e22,
            5e-324,
            f64::MIN_POSITIVE,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.01 * 3.0,
            29.99,
            // Ties: std rounds up, zmij to even (both go to std).
            -1_699_035_690_989_648.2,
            1.0 + 2f64.powi(-17),
            3.0 + 5.0 * 2f64.powi(-17),
        ];
        for v in edges {
            assert_eq!(display(v), format!("{v}"), "{v:e}");
        }
        for bits in stream(1).take(200_000) {
            let v = f64::from_bits(bits);
            assert_eq!(display(v), format!("{v}"), "bits {bits:#x}");
        }
        for (i, bits) in stream(2).take(200_000).enumerate() {
            let mantissa = (bits >> 11) as f64 / (1u64 << 53) as f64;
            let exp = (bits % 16) as i32 - 9;
            let v = mantissa * 10f64.powi(exp);
            let v = if i % 2 == 0 {
                v
            } else {
                (v * 1e3).round() / 1e3
            };
            assert_eq!(display(v), format!("{v}"), "{v:e}");
            assert_eq!(display(-v), format!("{}", -v), "{:e}", -v);
        }
        // Numbers with few binary digits after the point, where the ties live.
        for bits in stream(3).take(200_000) {
            let v = (bits >> 20) as f64 * 2f64.powi(-((bits % 40) as i32));
            assert_eq!(display(v), format!("{v}"), "{v:e}");
        }
    }
}
