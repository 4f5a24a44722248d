//! `shoal run --live`: Foxglove's WebSocket server (the SDK's) for the run, fed the same messages
//! as the recording ([`scene`](super::scene)) so that one layout opens either.
//!
//! The lockstep never waits for a viewer. The [`LiveSink`] runs on the recorder's thread (never
//! the engine's) and shows at most [`LIVE_HZ`] frames per second of wall time, whatever the pace:
//! at `--pace realtime` with dt = 0.01 s that is about every third tick, at `--pace max` as many
//! ticks are skipped as the engine runs ahead (the events in between still count: a trigger or a
//! delivery between two frames shows in the next). Each frame goes into every subscribed
//! client's bounded queue ([`BACKLOG`] messages), which drops its oldest messages when a client
//! does not keep up, so a slow or stalled viewer loses frames and costs nothing else. Nothing
//! here feeds back into the run: the trace is the same with or without viewers.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use foxglove::messages::{FrameTransforms, PoseInFrame, SceneUpdate};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Channel, Context, WebSocketServerHandle};
use shoal_engine::{Interrupted, Roster, Stop};

use super::scene::{SCENE_TOPIC, SceneState, ShoalVehicleState, TF_TOPIC, pose_topic, state_topic};
use super::{Sink, TickView};

/// Frames per second of wall time shown at most.
pub const LIVE_HZ: f64 = 30.0;

/// Messages queued per client before the oldest are dropped (about 30 frames of a dozen
/// vehicles: a second of a viewer's lag).
pub const BACKLOG: usize = 1024;

/// The default address of `--live`: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Why the live server could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The server's tokio runtime could not be built.
    #[error("live view: cannot start its runtime: {0}")]
    Runtime(#[source] std::io::Error),
    /// The WebSocket server could not listen.
    #[error("live view: cannot listen on {addr}: {err}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The SDK's error.
        #[source]
        err: foxglove::FoxgloveError,
    },
}

/// Notes the first subscription (for `--wait-viewer`).
struct Subscribed(Arc<AtomicBool>);

impl ServerListener for Subscribed {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.store(true, Ordering::Release);
    }
}

/// The running server (kept on the orchestrator's main thread; the sink goes to the recorder).
pub struct LiveServer {
    runtime: Option<tokio::runtime::Runtime>,
    handle: Option<WebSocketServerHandle>,
    addr: SocketAddr,
    subscribed: Arc<AtomicBool>,
}

impl LiveServer {
    /// Listen on `addr` (port 0: any free port) and create the channels of `roster`.
    pub fn start(addr: SocketAddr, roster: &Roster) -> Result<(Self, LiveSink), LiveError> {
        // One worker thread: the machine has two cores and the engine needs them.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live-view")
            .enable_all()
            .build()
            .map_err(LiveError::Runtime)?;
        let ctx = Context::new();
        let subscribed = Arc::new(AtomicBool::new(false));
        let handle = ctx
            .websocket_server()
            .name("shoal")
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(BACKLOG)
            .listener(Arc::new(Subscribed(subscribed.clone())))
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|err| LiveError::Bind { addr, err })?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        let sink = LiveSink::new(&ctx, roster);
        Ok((
            Self {
                runtime: Some(runtime),
                handle: Some(handle),
                addr: bound,
                subscribed,
            },
            sink,
        ))
    }

    /// The address it listens on (the port chosen, for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether a viewer subscribed to a channel yet.
    pub fn has_subscriber(&self) -> bool {
        self.subscribed.load(Ordering::Acquire)
    }

    /// What a viewer connects to.
    pub(crate) fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Hold the run until a viewer subscribed to a channel (or a signal stops it).
    pub(crate) fn wait_for_viewer(&self, stop: &Stop) -> Result<(), Interrupted> {
        while !self.has_subscriber() {
            stop.check()?;
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(())
    }

    /// Close every connection (giving the clients a second to take what is queued) and stop.
    pub fn stop(mut self) {
        if let (Some(handle), Some(rt)) = (self.handle.take(), self.runtime.as_ref()) {
            let shutdown = handle.stop();
            rt.block_on(async {
                let _ = tokio::time::timeout(Duration::from_secs(1), shutdown.wait()).await;
            });
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_millis(500));
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_background();
        }
    }
}

/// The live frames, decimated to [`LIVE_HZ`] of wall time (see the module doc).
pub struct LiveSink {
    /// The SDK context the channels and the server share: channels only hold a weak reference
    /// to it, so it must live as long as they do.
    _ctx: Arc<Context>,
    scene: SceneState,
    leader: Channel<PoseInFrame>,
    poses: Vec<Channel<PoseInFrame>>,
    states: Vec<Channel<ShoalVehicleState>>,
    tf: Channel<FrameTransforms>,
    scene_chan: Channel<SceneUpdate>,
    period: Duration,
    next: Option<Instant>,
    frames: u64,
}

impl LiveSink {
    fn new(ctx: &Arc<Context>, roster: &Roster) -> Self {
        let scene = SceneState::new(roster);
        let poses = scene
            .vehicles()
            .iter()
            .map(|v| ctx.channel_builder(pose_topic(v.id)).build())
            .collect();
        let states = scene
            .vehicles()
            .iter()
            .map(|v| {
                ctx.channel_builder(state_topic(v.id))
                    .add_metadata("channels", &v.kind.actuator_names().join(","))
                    .build()
            })
            .collect();
        Self {
            _ctx: ctx.clone(),
            leader: ctx.channel_builder(pose_topic(0)).build(),
            poses,
            states,
            tf: ctx.channel_builder(TF_TOPIC).build(),
            scene_chan: ctx.channel_builder(SCENE_TOPIC).build(),
            scene,
            period: Duration::from_secs_f64(1.0 / LIVE_HZ),
            next: None,
            frames: 0,
        }
    }

    /// Frames shown so far.
    pub(crate) fn frames(&self) -> u64 {
        self.frames
    }
}

impl Sink for LiveSink {
    fn tick(&mut self, view: &TickView<'_>) -> std::io::Result<()> {
        for e in view.events {
            self.scene.event(e);
        }
        let now = Instant::now();
        if !view.last && self.next.is_some_and(|next| now < next) {
            return Ok(());
        }
        self.next = Some(now + self.period);
        self.frames += 1;
        let f = self.scene.frame(view.t, &view.leader.eta, view.records);
        self.leader.log_with_time(&f.leader_pose, f.ns);
        self.tf.log_with_time(&f.transforms, f.ns);
        for ((pose, state), (p, s)) in f.vehicles.iter().zip(self.poses.iter().zip(&self.states)) {
            p.log_with_time(pose, f.ns);
            s.log_with_time(state, f.ns);
        }
        self.scene_chan
            .log_with_time(&self.scene.scene_update(f.ns, f.scene_changing), f.ns);
        Ok(())
    }
}
