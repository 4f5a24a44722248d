//! The MCAP sink: `trajectory.mcap`, what Foxglove (or the `mcap` tools) play back, written by
//! Foxglove's SDK (its MCAP writer and its typed protobuf schemas). It owns the file and nothing
//! else; the recorder hands it the ticks (on a thread of its own), so both engines produce the
//! same file.
//!
//! Layout (every message protobuf-encoded, every schema a protobuf `FileDescriptorSet`; the time
//! base is the simulated time, see [`scene`](super::scene)):
//! - the topics of [`scene`](super::scene) every `record_every` ticks (and at t_K):
//!   `/vehicle/<id>/pose`, `/vehicle/<id>/state`, `/tf`, `/scene`;
//! - `/events/trigger`, `/events/delivery`, `/events/loss`, `/events/fault` (fault_start,
//!   fault_end) and `/events/topology` (redraw, violation), `shoalevent.ShoalEvent` with the
//!   fields of `events.csv`, every tick.
//!
//! A channel enters the file with its first message (the SDK's writer registers channels
//! lazily), so an event topic nothing happened on is absent. Chunks are LZ4-compressed on the
//! writer's thread (no compression workers: the machine has two cores and the engine needs them).
//! Write errors are caught by the file adapter under the SDK and reported on the next item.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use foxglove::messages::{FrameTransforms, PoseInFrame, SceneEntity, SceneUpdate};
use foxglove::{
    Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata, RawChannel,
};
use serde::Serialize;
use shoal_engine::{Member, Role, Roster};
use shoal_protocol::time::tick_time;
use shoal_protocol::{Event, EventKind, VehicleRecord};

use super::TickView;
use super::scene::{
    SCENE_TOPIC, SceneState, ShoalEvent, ShoalVehicleState, TF_TOPIC, log_time_ns, pose_topic,
    stamp, state_topic,
};
use super::threaded::{Pool, Threaded, Worker, pool_capacity};

/// Why a recording could not be written. Each names the file.
#[derive(Debug, thiserror::Error)]
pub(crate) enum McapError {
    #[error("{}: {err}", path.display())]
    Io { path: PathBuf, err: io::Error },
    #[error("{}: writing MCAP: {err}", path.display())]
    Sdk {
        path: PathBuf,
        err: foxglove::FoxgloveError,
    },
    #[error("{}: {msg}", path.display())]
    Write { path: PathBuf, msg: String },
    #[error("{}: encoding a message on {topic}: {msg}", path.display())]
    Encode {
        path: PathBuf,
        topic: String,
        msg: String,
    },
    #[error(
        "{}: tick {k}: {got} vehicle records, the roster has {expected} vehicles",
        path.display()
    )]
    Records {
        path: PathBuf,
        k: u64,
        got: usize,
        expected: usize,
    },
}

/// Messages written per topic, returned by [`McapRecorder::finish`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub(crate) struct McapCounts {
    pub messages: BTreeMap<String, u64>,
}

#[cfg(test)]
impl McapCounts {
    /// Messages on `topic` (0 for a topic the file does not have).
    pub(crate) fn get(&self, topic: &str) -> u64 {
        self.messages.get(topic).copied().unwrap_or(0)
    }

    /// Messages on every topic.
    pub(crate) fn total(&self) -> u64 {
        self.messages.values().sum()
    }
}

pub(crate) const TRIGGER_TOPIC: &str = "/events/trigger";
pub(crate) const DELIVERY_TOPIC: &str = "/events/delivery";
pub(crate) const LOSS_TOPIC: &str = "/events/loss";
pub(crate) const FAULT_TOPIC: &str = "/events/fault";
pub(crate) const TOPOLOGY_TOPIC: &str = "/events/topology";
/// Only written if an event of an unknown kind turns up.
pub(crate) const OTHER_TOPIC: &str = "/events/other";

/// The file under the SDK's writer: a buffered file that keeps the first I/O error it met, since
/// the SDK's `log` calls do not return one (it would only surface at close).
struct WatchedFile {
    inner: BufWriter<File>,
    error: Arc<Mutex<Option<String>>>,
}

impl WatchedFile {
    fn watch<T>(&self, r: io::Result<T>) -> io::Result<T> {
        if let Err(e) = &r
            && let Ok(mut slot) = self.error.lock()
            && slot.is_none()
        {
            *slot = Some(e.to_string());
        }
        r
    }
}

impl Write for WatchedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let r = self.inner.write(buf);
        self.watch(r)
    }

    fn flush(&mut self) -> io::Result<()> {
        let r = self.inner.flush();
        self.watch(r)
    }
}

impl Seek for WatchedFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let r = self.inner.seek(pos);
        self.watch(r)
    }
}

/// A message the SDK's encoder refused (it cannot, into a growing buffer; kept typed anyway).
struct EncodeFailed {
    topic: String,
    msg: String,
}

impl EncodeFailed {
    /// The error of the recording at `path`.
    fn at(self, path: &Path) -> McapError {
        McapError::Encode {
            path: path.to_path_buf(),
            topic: self.topic,
            msg: self.msg,
        }
    }
}

/// Append `msg`'s protobuf encoding to `buf`.
fn encode_into<T: foxglove::Encode>(
    msg: &T,
    buf: &mut Vec<u8>,
    topic: &str,
) -> Result<(), EncodeFailed> {
    msg.encode(buf).map_err(|e| EncodeFailed {
        topic: topic.to_string(),
        msg: e.to_string(),
    })
}

/// Append `v` as a protobuf varint.
fn push_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

/// `/scene`'s bytes without encoding the fixed entities again at every frame. Each one's encoding
/// without its timestamp is kept; a frame writes, per fixed entity, the `entities` key, the
/// length, the frame's timestamp field, the kept bytes, and then the changing entities as the
/// encoder writes them. Protobuf puts a message's fields in field-number order, the timestamp is
/// `SceneEntity`'s field 1 and `entities` is `SceneUpdate`'s field 2 (field 1, the deletions, is
/// empty), so these are the bytes of the whole update encoded at once (a unit test compares
/// them). Encoding the shapes, names and colours of every vehicle at 10 Hz was most of the
/// writer's work.
struct SceneBytes {
    /// Each fixed entity's encoding, timestamp left out.
    fixed: Vec<Vec<u8>>,
    buf: Vec<u8>,
    stamp: Vec<u8>,
}

/// The key of `SceneUpdate.entities`: field 2, length-delimited.
const ENTITIES_KEY: u8 = (2 << 3) | 2;

impl SceneBytes {
    fn new(fixed: &[SceneEntity]) -> Result<Self, EncodeFailed> {
        let fixed = fixed
            .iter()
            .map(|e| {
                let mut b = Vec::new();
                encode_into(e, &mut b, SCENE_TOPIC).map(|()| b)
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            fixed,
            buf: Vec::with_capacity(4096),
            stamp: Vec::with_capacity(16),
        })
    }

    /// The update at log time `ns` with the frame's changing entities.
    fn frame(&mut self, ns: u64, changing: Vec<SceneEntity>) -> Result<&[u8], EncodeFailed> {
        self.stamp.clear();
        let only_stamp = SceneEntity {
            timestamp: Some(stamp(ns)),
            ..Default::default()
        };
        encode_into(&only_stamp, &mut self.stamp, SCENE_TOPIC)?;
        self.buf.clear();
        for e in &self.fixed {
            self.buf.push(ENTITIES_KEY);
            push_varint(&mut self.buf, (self.stamp.len() + e.len()) as u64);
            self.buf.extend_from_slice(&self.stamp);
            self.buf.extend_from_slice(e);
        }
        let rest = SceneUpdate {
            deletions: Vec::new(),
            entities: changing,
        };
        encode_into(&rest, &mut self.buf, SCENE_TOPIC)?;
        Ok(&self.buf)
    }
}

/// One channel of messages of type `T` and the messages written on it. Each message is encoded
/// into a buffer kept across messages and logged as bytes: the SDK's typed `log` encodes into a
/// fresh small-vector buffer that checks its capacity at every byte written, which cost the
/// writer's thread a fifth of its time (docs/decisions.md, "Outputs").
struct Counted<T: foxglove::Encode> {
    chan: Arc<RawChannel>,
    buf: Vec<u8>,
    n: u64,
    _message: PhantomData<fn(&T)>,
}

impl<T: foxglove::Encode> Counted<T> {
    fn new(
        ctx: &Arc<Context>,
        topic: String,
        meta: BTreeMap<String, String>,
    ) -> Result<Self, foxglove::FoxgloveError> {
        let chan = ctx
            .channel_builder(topic)
            .metadata(meta)
            .message_encoding(T::get_message_encoding())
            .schema(T::get_schema())
            .build_raw()?;
        Ok(Self {
            chan,
            buf: Vec::with_capacity(1024),
            n: 0,
            _message: PhantomData,
        })
    }

    fn log(&mut self, msg: &T, ns: u64) -> Result<(), EncodeFailed> {
        self.buf.clear();
        encode_into(msg, &mut self.buf, self.chan.topic())?;
        self.chan
            .log_with_meta(&self.buf, PartialMetadata::with_log_time(ns));
        self.n += 1;
        Ok(())
    }

    /// Log a message already encoded (its bytes are what `log` would have written).
    fn log_encoded(&mut self, bytes: &[u8], ns: u64) {
        self.chan
            .log_with_meta(bytes, PartialMetadata::with_log_time(ns));
        self.n += 1;
    }

    fn count(&self, counts: &mut BTreeMap<String, u64>) {
        if self.n > 0 {
            counts.insert(self.chan.topic().to_string(), self.n);
        }
    }
}

/// Writes `trajectory.mcap` (or any path) tick by tick; see the module doc for the layout.
///
/// Dropping it without [`finish`](Self::finish) still closes the file as a valid MCAP (the SDK's
/// writer finishes on drop), but then errors go unseen.
pub(crate) struct McapRecorder {
    path: PathBuf,
    /// The SDK context the channels and the writer share (this file's alone).
    _ctx: Arc<Context>,
    writer: Option<McapWriterHandle<WatchedFile>>,
    error: Arc<Mutex<Option<String>>>,
    dt: f64,
    scene: SceneState,
    scene_bytes: SceneBytes,
    leader: Counted<PoseInFrame>,
    poses: Vec<Counted<PoseInFrame>>,
    states: Vec<Counted<ShoalVehicleState>>,
    tf: Counted<FrameTransforms>,
    scene_chan: Counted<SceneUpdate>,
    trigger: Counted<ShoalEvent>,
    delivery: Counted<ShoalEvent>,
    loss: Counted<ShoalEvent>,
    fault: Counted<ShoalEvent>,
    topology: Counted<ShoalEvent>,
    other: Counted<ShoalEvent>,
    /// On its thread: where an item's buffers go back to the feeding side (see [`McapFeed`]).
    spare: Option<Spares>,
}

/// What crosses to the MCAP writer's thread.
pub(crate) enum McapInput {
    /// Every vehicle's pose and state at tick k.
    Poses {
        k: u64,
        leader_eta: [f64; 6],
        records: Vec<VehicleRecord>,
    },
    /// The events of tick k.
    Events { k: u64, events: Vec<Event> },
}

/// Items queued for the MCAP writer at most, and per hand-over.
const QUEUE_BATCHES: usize = 64;
const BATCH_ITEMS: usize = 64;

/// Buffers that cross to the MCAP writer and come back (see [`Pool`]): every item a full queue
/// holds and the two batches being filled and written.
const SPARE_ITEMS: usize = (QUEUE_BATCHES + 2) * BATCH_ITEMS;

/// The buffers of [`McapInput`], kept for reuse.
#[derive(Debug, Clone)]
struct Spares {
    records: Pool<Vec<VehicleRecord>>,
    events: Pool<Vec<Event>>,
}

/// The MCAP writer on its own thread, fed from the recorder's.
pub(crate) struct McapFeed {
    thread: Threaded<McapRecorder>,
    spare: Spares,
}

impl McapFeed {
    /// Start `mcap` on its thread.
    pub(crate) fn spawn(mut mcap: McapRecorder) -> io::Result<Self> {
        let record_bytes = mcap.poses.len() * std::mem::size_of::<VehicleRecord>();
        let spare = Spares {
            records: Pool::new(pool_capacity(SPARE_ITEMS, 2 * BATCH_ITEMS, record_bytes)),
            events: Pool::new(SPARE_ITEMS),
        };
        mcap.spare = Some(spare.clone());
        Ok(Self {
            thread: Threaded::spawn(mcap, "mcap", BATCH_ITEMS, QUEUE_BATCHES)?,
            spare,
        })
    }

    /// Hand a tick over: the events of every tick but the topology switches, which happen every
    /// tick and stay in `events.csv`, then the poses every `record_every` ticks (and at t_K), so
    /// that a frame shows its own tick's triggers and deliveries.
    pub(crate) fn send(&mut self, view: &TickView<'_>, record_every: u64) -> io::Result<()> {
        let shown = |e: &&Event| e.kind() != Some(EventKind::Topology);
        if view.events.iter().any(|e| shown(&e)) {
            let mut events = self.spare.events.take();
            events.clear();
            events.extend(view.events.iter().filter(shown).copied());
            self.thread.push(McapInput::Events { k: view.k, events })?;
        }
        if view.last || view.k.is_multiple_of(record_every.max(1)) {
            let mut records = self.spare.records.take();
            records.clear();
            records.extend_from_slice(view.records);
            self.thread.push(McapInput::Poses {
                k: view.k,
                leader_eta: view.leader.eta,
                records,
            })?;
        }
        Ok(())
    }

    /// Hand over everything queued and wait until it is written.
    pub(crate) fn flush(&mut self) -> io::Result<()> {
        self.thread.flush()
    }

    /// Hand over everything queued and close the file.
    pub(crate) fn finish(self) -> io::Result<McapCounts> {
        self.thread.finish()
    }
}

impl Worker for McapRecorder {
    type Item = McapInput;
    type Output = McapCounts;

    fn item(&mut self, item: McapInput) -> io::Result<()> {
        match item {
            McapInput::Poses {
                k,
                leader_eta,
                records,
            } => {
                let done = self.poses(k, &leader_eta, &records);
                if let Some(spare) = &self.spare {
                    spare.records.give(records);
                }
                done
            }
            McapInput::Events { k, events } => {
                let done = McapRecorder::events(self, k, &events);
                if let Some(spare) = &self.spare {
                    spare.events.give(events);
                }
                done
            }
        }
        .map_err(io::Error::other)
    }

    fn flush(&mut self) -> io::Result<()> {
        McapRecorder::flush(self).map_err(io::Error::other)
    }

    fn finish(self) -> io::Result<McapCounts> {
        McapRecorder::finish(self).map_err(io::Error::other)
    }
}

fn member_meta(n: &Member) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("id".to_string(), n.id.to_string()),
        ("name".to_string(), n.name.clone()),
        ("kind".to_string(), n.kind.name().to_string()),
    ])
}

impl McapRecorder {
    /// Create the file and the channels.
    pub(crate) fn create(path: &Path, roster: &Roster, dt: f64) -> Result<Self, McapError> {
        let file = File::create(path).map_err(|err| McapError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        let error = Arc::new(Mutex::new(None));
        let file = WatchedFile {
            inner: BufWriter::with_capacity(1 << 20, file),
            error: error.clone(),
        };
        let ctx = Context::new();
        let options = McapWriteOptions::new()
            // LZ4 rather than zstd level 1: the writer's thread spent a fifth less CPU on the paper
            // run (564 against 709 ms, medians of three perf runs side by side) for a file 22 %
            // larger (21.0 against 17.3 MB); Foxglove and the mcap tools read both.
            .compression(Some(McapCompression::Lz4));
        // An I/O failure under the SDK (the header is written at once) says it best in the OS's
        // words, as in `sdk_err`.
        let sdk = |err| match error.lock().ok().and_then(|e| e.clone()) {
            Some(msg) => McapError::Write {
                path: path.to_path_buf(),
                msg,
            },
            None => McapError::Sdk {
                path: path.to_path_buf(),
                err,
            },
        };
        let writer = ctx
            .mcap_writer_with_options(options)
            .create(file)
            .map_err(sdk)?;
        writer
            .write_metadata(
                "shoal.run",
                BTreeMap::from([
                    ("dt_s".to_string(), format!("{dt}")),
                    (
                        "frame".to_string(),
                        "NED: x north, y east, z down".to_string(),
                    ),
                    (
                        "time".to_string(),
                        "log time = simulated time t_k in ns from the start of the run".to_string(),
                    ),
                    (
                        "roster".to_string(),
                        serde_json::to_string(roster).unwrap_or_default(),
                    ),
                ]),
            )
            .map_err(sdk)?;
        let leader_meta = roster
            .members
            .iter()
            .find(|n| n.role == Role::Leader)
            .map(member_meta)
            .unwrap_or_default();
        let mut poses = Vec::new();
        let mut states = Vec::new();
        for n in roster.vehicles() {
            let mut meta = member_meta(n);
            poses.push(Counted::new(&ctx, pose_topic(n.id), meta.clone()).map_err(sdk)?);
            meta.insert("channels".into(), n.kind.actuator_names().join(","));
            states.push(Counted::new(&ctx, state_topic(n.id), meta).map_err(sdk)?);
        }
        let none = BTreeMap::new;
        let scene = SceneState::new(roster);
        Ok(Self {
            path: path.to_path_buf(),
            writer: Some(writer),
            error: error.clone(),
            dt,
            scene_bytes: SceneBytes::new(scene.fixed_entities()).map_err(|e| e.at(path))?,
            scene,
            leader: Counted::new(&ctx, pose_topic(0), leader_meta).map_err(sdk)?,
            poses,
            states,
            tf: Counted::new(&ctx, TF_TOPIC.into(), none()).map_err(sdk)?,
            scene_chan: Counted::new(&ctx, SCENE_TOPIC.into(), none()).map_err(sdk)?,
            trigger: Counted::new(&ctx, TRIGGER_TOPIC.into(), none()).map_err(sdk)?,
            delivery: Counted::new(&ctx, DELIVERY_TOPIC.into(), none()).map_err(sdk)?,
            loss: Counted::new(&ctx, LOSS_TOPIC.into(), none()).map_err(sdk)?,
            fault: Counted::new(&ctx, FAULT_TOPIC.into(), none()).map_err(sdk)?,
            topology: Counted::new(&ctx, TOPOLOGY_TOPIC.into(), none()).map_err(sdk)?,
            other: Counted::new(&ctx, OTHER_TOPIC.into(), none()).map_err(sdk)?,
            spare: None,
            _ctx: ctx,
        })
    }

    /// The first write error the file met, if any.
    fn check(&self) -> Result<(), McapError> {
        match self.error.lock().ok().and_then(|e| e.clone()) {
            Some(msg) => Err(McapError::Write {
                path: self.path.clone(),
                msg,
            }),
            None => Ok(()),
        }
    }

    fn sdk_err(&self, err: foxglove::FoxgloveError) -> McapError {
        // An I/O failure says it best in the OS's words ("No space left on device").
        match self.check() {
            Err(e) => e,
            Ok(()) => McapError::Sdk {
                path: self.path.clone(),
                err,
            },
        }
    }

    /// A recorded tick: the leader's full-layout pose η₀ and every vehicle's record (roster
    /// vehicle order, native layout).
    pub(crate) fn poses(
        &mut self,
        k: u64,
        leader_eta: &[f64; 6],
        records: &[VehicleRecord],
    ) -> Result<(), McapError> {
        if records.len() != self.poses.len() {
            return Err(McapError::Records {
                path: self.path.clone(),
                k,
                got: records.len(),
                expected: self.poses.len(),
            });
        }
        let f = self.scene.frame(tick_time(k, self.dt), leader_eta, records);
        let enc = |e: EncodeFailed| e.at(&self.path);
        self.leader.log(&f.leader_pose, f.ns).map_err(enc)?;
        self.tf.log(&f.transforms, f.ns).map_err(enc)?;
        for ((pose, state), (p, s)) in f
            .vehicles
            .iter()
            .zip(self.poses.iter_mut().zip(self.states.iter_mut()))
        {
            p.log(pose, f.ns).map_err(enc)?;
            s.log(state, f.ns).map_err(enc)?;
        }
        let bytes = self
            .scene_bytes
            .frame(f.ns, f.scene_changing)
            .map_err(enc)?;
        self.scene_chan.log_encoded(bytes, f.ns);
        self.check()
    }

    /// Every event of tick k (the recorder's own trigger and fault events and the channel's).
    pub(crate) fn events(&mut self, k: u64, events: &[Event]) -> Result<(), McapError> {
        let t = tick_time(k, self.dt);
        let ns = log_time_ns(t);
        for e in events {
            self.scene.event(e);
            let chan = match e.kind() {
                Some(EventKind::Trigger) => &mut self.trigger,
                Some(EventKind::Delivery) => &mut self.delivery,
                Some(EventKind::Loss) => &mut self.loss,
                Some(EventKind::FaultStart | EventKind::FaultEnd) => &mut self.fault,
                Some(EventKind::Topology | EventKind::Redraw | EventKind::Violation) => {
                    &mut self.topology
                }
                None => &mut self.other,
            };
            chan.log(&ShoalEvent::of(e, tick_time(e.tick, self.dt)), ns)
                .map_err(|e| e.at(&self.path))?;
        }
        self.check()
    }

    /// Close the current chunk and push it to the file (what a crash flush calls).
    pub(crate) fn flush(&mut self) -> Result<(), McapError> {
        if let Some(w) = &self.writer {
            w.flush().map_err(|e| self.sdk_err(e))?;
        }
        self.check()
    }

    /// Write the summary section and close the file; the message count of every topic.
    pub(crate) fn finish(mut self) -> Result<McapCounts, McapError> {
        if let Some(w) = self.writer.take() {
            let mut file = w.close().map_err(|e| self.sdk_err(e))?;
            file.flush().map_err(|err| McapError::Io {
                path: self.path.clone(),
                err,
            })?;
        }
        self.check()?;
        let mut messages = BTreeMap::new();
        self.leader.count(&mut messages);
        for c in &self.poses {
            c.count(&mut messages);
        }
        for c in &self.states {
            c.count(&mut messages);
        }
        self.tf.count(&mut messages);
        self.scene_chan.count(&mut messages);
        for c in [
            &self.trigger,
            &self.delivery,
            &self.loss,
            &self.fault,
            &self.topology,
            &self.other,
        ] {
            c.count(&mut messages);
        }
        Ok(McapCounts { messages })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;
    use shoal_protocol::{AgentTelemetry, TELEMETRY_DAFTC, VehicleKind, VehicleState};
    use std::collections::HashMap;
    use std::process::Command;

    fn roster() -> Roster {
        let node = |id: u32, kind: VehicleKind, role: Role| Member {
            id,
            name: if id == 0 {
                "leader".into()
            } else {
                format!("{} {id}", kind.name().to_uppercase())
            },
            kind,
            role,
            offset_ned_m: (role != Role::Leader).then_some([-10.0 * id as f64, 5.0, 0.0]),
            tau_max: None,
        };
        Roster {
            members: vec![
                node(0, VehicleKind::Usv, Role::Leader),
                node(1, VehicleKind::Usv, Role::Daftc),
                node(2, VehicleKind::Auv, Role::Daftc),
                node(3, VehicleKind::Auv, Role::OpenLoop),
            ],
        }
    }

    fn record(id: u32, dof: u32, k: u64) -> VehicleRecord {
        let t = k as f64 * 0.01;
        let mut telemetry = AgentTelemetry::NONE;
        if id != 3 {
            telemetry.kind = TELEMETRY_DAFTC;
            telemetry.sigma = 10.0;
            telemetry.lambda_hat = [1.0; 6];
            telemetry.triggered = u32::from(k == 0);
        }
        VehicleRecord {
            state: VehicleState {
                id,
                dof,
                eta: [t, 2.0, 0.3, 0.01, -0.02, 0.5],
                nu: [1.5, 0.1, 0.0, 0.0, 0.0, 0.0],
            },
            tau: [100.0, f64::NAN, 3.0, 0.0, 0.0, 0.0],
            tau_act: [75.0, 0.0, 3.0, 0.0, 0.0, 0.0],
            telemetry,
        }
    }

    /// The kept bytes of the fixed entities plus the frame's stamp are the encoder's bytes of
    /// the whole update, at log times whose timestamps encode to different lengths, with and
    /// without changing entities (links up, a trigger marker).
    #[test]
    fn scene_bytes_are_the_whole_updates_encoding() {
        let mut scene = SceneState::new(&roster());
        let mut bytes = match SceneBytes::new(scene.fixed_entities()) {
            Ok(b) => b,
            Err(e) => panic!("{}: {}", e.topic, e.msg),
        };
        let records = [record(1, 3, 0), record(2, 6, 0), record(3, 6, 0)];
        let leader = [1.0, -2.0, 0.0, 0.0, 0.0, 0.2];
        for (i, ns) in [0u64, 10_000_000, 1_500_000_000, 799_990_000_000]
            .into_iter()
            .enumerate()
        {
            if i == 2 {
                scene.event(&Event::new(0, EventKind::Delivery).link(1, 2));
                scene.event(&Event::new(0, EventKind::Trigger).node(1));
            }
            let f = scene.frame(ns as f64 * 1e-9, &leader, &records);
            let whole = scene.scene_update(f.ns, f.scene_changing.clone());
            let mut want = Vec::new();
            if let Err(e) = encode_into(&whole, &mut want, SCENE_TOPIC) {
                panic!("{}", e.msg);
            }
            let got = match bytes.frame(f.ns, f.scene_changing) {
                Ok(b) => b.to_vec(),
                Err(e) => panic!("{}", e.msg),
            };
            assert_eq!(got, want, "log time {ns} ns");
            assert_eq!(
                whole.entities.len(),
                scene.fixed_entities().len() + 2 + usize::from(i == 2)
            );
        }
    }

    /// 31 ticks, poses every 10 (4 recorded ticks), a handful of events of every kind.
    fn write_synthetic(path: &Path) -> McapCounts {
        let roster = roster();
        let mut rec = match McapRecorder::create(path, &roster, 0.01) {
            Ok(r) => r,
            Err(e) => panic!("{e}"),
        };
        for k in 0..=30u64 {
            let mut events = vec![Event::new(k, EventKind::Redraw).value(1.0)];
            if k % 3 == 0 {
                events.push(
                    Event::new(k, EventKind::Trigger)
                        .node(1)
                        .seq(k / 3)
                        .sent(0.0),
                );
            }
            if k % 2 == 0 {
                events.push(
                    Event::new(k, EventKind::Delivery)
                        .node(2)
                        .link(1, 2)
                        .seq(k)
                        .sent(0.0)
                        .arrival(k as f64 * 0.01)
                        .detail("a \"quoted\", detail"),
                );
            }
            if k == 7 {
                events.push(
                    Event::new(k, EventKind::Loss)
                        .link(0, 1)
                        .detail("link_down"),
                );
                events.push(Event::new(k, EventKind::FaultStart).node(1).value(0.75));
            }
            if let Err(e) = rec.events(k, &events) {
                panic!("{e}");
            }
            if k % 10 == 0 {
                let records = [record(1, 3, k), record(2, 6, k), record(3, 6, k)];
                let leader = [k as f64 * 0.03, 0.0, 0.0, 0.0, 0.0, 0.2];
                if let Err(e) = rec.poses(k, &leader, &records) {
                    panic!("{e}");
                }
            }
        }
        match rec.finish() {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn counts_are_per_topic() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let counts = write_synthetic(&dir.path().join("r.mcap"));
        for id in 0..=3 {
            assert_eq!(counts.get(&pose_topic(id)), 4, "pose of {id}");
        }
        assert_eq!(
            counts.get(&state_topic(0)),
            0,
            "the leader has no state topic"
        );
        assert_eq!(counts.get(&state_topic(2)), 4);
        assert_eq!(counts.get(TF_TOPIC), 4);
        assert_eq!(counts.get(SCENE_TOPIC), 4);
        assert_eq!(counts.get(TOPOLOGY_TOPIC), 31);
        assert_eq!(counts.get(TRIGGER_TOPIC), 11);
        assert_eq!(counts.get(DELIVERY_TOPIC), 16);
        assert_eq!(counts.get(LOSS_TOPIC), 1);
        assert_eq!(counts.get(FAULT_TOPIC), 1);
        assert!(!counts.messages.contains_key(OTHER_TOPIC));
    }

    #[test]
    fn the_mcap_crate_reads_it_back() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("r.mcap");
        let counts = write_synthetic(&path);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));

        let summary = match mcap::Summary::read(&bytes) {
            Ok(Some(s)) => s,
            other => panic!("no summary: {other:?}"),
        };
        let stats = summary.stats.as_ref().unwrap_or_else(|| panic!("no stats"));
        assert_eq!(stats.message_count, counts.total());
        assert!(stats.chunk_count >= 1, "chunked");
        assert!(
            summary.chunk_indexes.iter().all(|c| c.compression == "lz4"),
            "every chunk LZ4-compressed"
        );
        let pose_channels: Vec<_> = summary
            .channels
            .values()
            .filter(|c| c.topic.ends_with("/pose"))
            .collect();
        assert_eq!(
            pose_channels.len(),
            4,
            "one pose channel per vehicle, leader included"
        );
        for c in &pose_channels {
            let schema = c.schema.as_ref().unwrap_or_else(|| panic!("schema"));
            assert_eq!(schema.name, "foxglove.PoseInFrame");
            assert_eq!(schema.encoding, "protobuf");
            assert_eq!(c.message_encoding, "protobuf");
        }

        let mut seen: HashMap<String, u64> = HashMap::new();
        let stream = mcap::MessageStream::new(&bytes).unwrap_or_else(|e| panic!("{e}"));
        let mut last_time: HashMap<u16, u64> = HashMap::new();
        for m in stream {
            let m = m.unwrap_or_else(|e| panic!("{e}"));
            *seen.entry(m.channel.topic.clone()).or_default() += 1;
            let prev = last_time.insert(m.channel.id, m.log_time).unwrap_or(0);
            assert!(
                m.log_time >= prev,
                "log_time goes forward on {}",
                m.channel.topic
            );
            if m.channel.topic == "/vehicle/1/pose" && m.log_time == 100_000_000 {
                let v = PoseInFrame::decode(&m.data[..]).unwrap_or_else(|e| panic!("{e}"));
                // t = 0.1 s, a USV: native [x, y, ψ] lands in the full layout, z = 0.
                let stamp = v.timestamp.unwrap_or_else(|| panic!("timestamp"));
                assert_eq!((stamp.sec(), stamp.nsec()), (0, 100_000_000));
                assert_eq!(v.frame_id, "ned");
                let pose = v.pose.unwrap_or_else(|| panic!("pose"));
                let p = pose.position.unwrap_or_else(|| panic!("position"));
                assert_eq!((p.x, p.z), (0.1, 0.0));
                let q = pose.orientation.unwrap_or_else(|| panic!("orientation"));
                // A USV's ψ is native index 2 (0.3 rad); roll and pitch are 0.
                assert!((q.z - (0.15f64).sin()).abs() < 1e-12);
                assert!(q.x.abs() < 1e-12);
            }
            if m.channel.topic == TF_TOPIC && m.log_time == 0 {
                let v = FrameTransforms::decode(&m.data[..]).unwrap_or_else(|e| panic!("{e}"));
                let children: Vec<_> = v
                    .transforms
                    .iter()
                    .map(|t| t.child_frame_id.as_str())
                    .collect();
                assert_eq!(
                    children,
                    ["ned", "vehicle_0", "vehicle_1", "vehicle_2", "vehicle_3"]
                );
            }
            if m.channel.topic == SCENE_TOPIC && m.log_time == 0 {
                let v = SceneUpdate::decode(&m.data[..]).unwrap_or_else(|e| panic!("{e}"));
                let ids: Vec<_> = v.entities.iter().map(|e| e.id.as_str()).collect();
                assert_eq!(
                    ids,
                    [
                        "vehicle/0",
                        "vehicle/1",
                        "vehicle/2",
                        "vehicle/3",
                        "slots",
                        "links",
                        "trigger/1"
                    ],
                    "the shapes, the slots, the links and the trigger of tick 0"
                );
                let slots = &v.entities[4];
                assert_eq!(slots.spheres.len(), 3, "a slot for every follower");
                let links = &v.entities[5];
                assert_eq!(
                    links.lines[0].points.len(),
                    2,
                    "the link 1 → 2 delivered at tick 0"
                );
            }
        }
        for (topic, n) in &counts.messages {
            assert_eq!(seen.get(topic).copied().unwrap_or(0), *n, "{topic}");
        }
    }

    #[test]
    fn a_wrong_record_count_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("r.mcap");
        let mut rec =
            McapRecorder::create(&path, &roster(), 0.01).unwrap_or_else(|e| panic!("{e}"));
        let err = rec
            .poses(0, &[0.0; 6], &[record(1, 3, 0)])
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            err.contains("r.mcap") && err.contains("1 vehicle records"),
            "{err}"
        );
        let err = McapRecorder::create(&dir.path().join("no/such/dir/r.mcap"), &roster(), 0.01)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(err.contains("no/such/dir/r.mcap"), "{err}");
    }

    /// A full disk under the SDK's writer (whose `log` returns nothing) still surfaces, in the
    /// OS's words, at creation or on the next item.
    #[test]
    fn a_write_error_under_the_sdk_comes_back() {
        // Linux always has /dev/full; a machine without it fails here rather than skips.
        assert!(Path::new("/dev/full").exists(), "no /dev/full");
        // The header and the metadata may already fail (when the writer flushes them), or the
        // first chunk does.
        let err = match McapRecorder::create(Path::new("/dev/full"), &roster(), 0.01) {
            Err(e) => e.to_string(),
            Ok(mut rec) => {
                let records = [record(1, 3, 0), record(2, 6, 0), record(3, 6, 0)];
                (0..100_000u64)
                    .find_map(|k| rec.poses(k, &[0.0; 6], &records).err())
                    .or_else(|| rec.flush().err())
                    .map(|e| e.to_string())
                    .unwrap_or_default()
            }
        };
        assert!(err.contains("No space left on device"), "{err}");
    }

    #[test]
    fn the_recorder_can_move_to_the_recorder_thread() {
        fn send<T: Send>() {}
        send::<McapRecorder>();
    }

    /// The Python reader (`tests/tests/mcap_reader.py`) with its protobuf decoder on the
    /// synthetic file, with the counts the writer returned: what a Foxglove-side reader decodes
    /// matches what Shoal says it wrote.
    #[test]
    fn the_python_mcap_package_reads_it_back() {
        let has_mcap = Command::new("python3")
            .args(["-c", "import mcap, mcap_protobuf"])
            .output()
            .is_ok_and(|o| o.status.success());
        // The reader is part of the test command (README, `.ci/run`): fail rather than pass
        // unread.
        assert!(
            has_mcap,
            "`python3 -c \"import mcap, mcap_protobuf\"` fails (pip install mcap \
             mcap-protobuf-support; the README's test command does)"
        );
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("r.mcap");
        let counts = write_synthetic(&path);
        let expected = dir.path().join("expected.json");
        let json = serde_json::json!({
            "vehicles": [0, 1, 2, 3],
            "messages": counts.messages,
            "exact_topics": true,
        });
        std::fs::write(&expected, json.to_string()).unwrap_or_else(|e| panic!("{e}"));
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/tests/mcap_reader.py");
        let out = Command::new("python3")
            .arg(&script)
            .arg(&path)
            .arg(&expected)
            .output()
            .unwrap_or_else(|e| panic!("{}: {e}", script.display()));
        assert!(
            out.status.success(),
            "{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// What a recording costs on the paper run's traffic (80 000 ticks, poses every 10 ticks, a
    /// delivery every other tick): run with
    /// `cargo test --release -p shoal-orchestrator --bin shoal mcap_cost -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn mcap_cost_of_a_paper_run() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("r.mcap");
        let started = std::time::Instant::now();
        let mut rec =
            McapRecorder::create(&path, &roster(), 0.01).unwrap_or_else(|e| panic!("{e}"));
        let mut events = Vec::new();
        for k in 0..=80_000u64 {
            events.clear();
            if k % 2 == 0 {
                events.push(
                    Event::new(k, EventKind::Delivery)
                        .node(1)
                        .link(0, 1)
                        .seq(k)
                        .sent(k as f64 * 0.01 - 0.2)
                        .arrival(k as f64 * 0.01 - 0.01),
                );
            }
            if k % 10 == 0 {
                events.push(
                    Event::new(k, EventKind::Trigger)
                        .node(0)
                        .seq(k / 10)
                        .sent(0.0),
                );
            }
            rec.events(k, &events).unwrap_or_else(|e| panic!("{e}"));
            if k % 10 == 0 {
                let records = [record(1, 3, k), record(2, 6, k), record(3, 6, k)];
                rec.poses(k, &[k as f64 * 0.03, 0.0, 0.0, 0.0, 0.0, 0.2], &records)
                    .unwrap_or_else(|e| panic!("{e}"));
            }
        }
        let counts = rec.finish().unwrap_or_else(|e| panic!("{e}"));
        let secs = started.elapsed().as_secs_f64();
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        eprintln!(
            "{} messages in {secs:.3} s ({:.0} ns each), {} bytes",
            counts.total(),
            secs * 1e9 / counts.total() as f64,
            size
        );
    }
}
