//! Live fault injection over the run's `inject` request-response service: the reply the
//! orchestrator sends, and the client side of `shoal inject`.

use std::time::{Duration, Instant};

use iceoryx2::prelude::ServiceName;
use shoal_transport::lockstep::{
    INJECT_REPLY_BYTES, INJECT_TEXT_BYTES, InjectReply, InjectRequest, get_text, put_text,
};
use shoal_transport::names;

use crate::registry;
use shoal_transport::ipc;

/// A reply for the injector.
pub(crate) fn reply(accepted: bool, tick: u64, message: &str) -> InjectReply {
    let mut r = InjectReply {
        accepted: accepted as u32,
        len: 0,
        tick,
        message: [0; INJECT_REPLY_BYTES],
    };
    r.len = put_text(&mut r.message, message);
    r
}

/// What the run answered to an injection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InjectAnswer {
    /// Accepted; the text says when it takes effect.
    Accepted(String),
    /// Refused as invalid; the text says why.
    Refused(String),
}

/// Send `text` (a `[[fault]]` document) to the running simulation `run_id` and wait up to 5 s
/// for its answer. `Err` when the run cannot be reached.
pub fn send_inject(run_id: &str, text: &str) -> Result<InjectAnswer, String> {
    if text.len() > INJECT_TEXT_BYTES {
        return Err(format!(
            "the fault text is longer than {INJECT_TEXT_BYTES} bytes"
        ));
    }
    let cfg = ipc::run_config(&registry::iox_prefix(run_id), &registry::iox_root(run_id))
        .map_err(|e| e.to_string())?;
    let node = ipc::run_node(&cfg, &format!("inject-{}", std::process::id()))
        .map_err(|e| e.to_string())?;
    let name = ServiceName::new(names::INJECT).map_err(|e| format!("{e:?}"))?;
    let service = node
        .service_builder(&name)
        .request_response::<InjectRequest, InjectReply>()
        .open()
        .map_err(|e| format!("opening the run's inject service: {e:?}"))?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| format!("{e:?}"))?;
    let mut req = InjectRequest {
        len: 0,
        _pad: 0,
        text: [0; INJECT_TEXT_BYTES],
    };
    req.len = put_text(&mut req.text, text);
    let pending = client
        .send_copy(req)
        .map_err(|e| format!("sending: {e:?}"))?;
    let t0 = Instant::now();
    loop {
        if let Some(r) = pending.receive().map_err(|e| format!("{e:?}"))? {
            let message = get_text(&r.message, r.len);
            return Ok(if r.accepted != 0 {
                InjectAnswer::Accepted(message)
            } else {
                InjectAnswer::Refused(message)
            });
        }
        if t0.elapsed() > Duration::from_secs(5) {
            return Err("the run did not answer within 5 s".into());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}
