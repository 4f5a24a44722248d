//! The two messages of a remote agent's tick (docs/protocol.md §8.3), as the bytes of their
//! `#[repr(C)]` layouts: zerocopy proves at compile time that none has padding.

use shoal_agents::AgentOutput;
use shoal_protocol::{Command, Delivery, VehicleState};
use shoal_transport::lockstep::SampleMsg;
use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout};

/// Bridge → remote agent: tick k's inputs. Followed by `deliveries` × `Delivery`.
#[derive(Debug, Clone, Copy, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[repr(C)]
pub(crate) struct TickIn {
    pub(crate) tick: u64,
    /// 1 when `own` holds the vehicle's state of tick k.
    pub(crate) has_own: u32,
    pub(crate) deliveries: u32,
    pub(crate) own: VehicleState,
}

/// Remote agent → bridge: tick k's command and sample message, exactly what a local agent
/// publishes on `commands` and `samples`.
#[derive(Debug, Clone, Copy, IntoBytes, FromBytes, Immutable, KnownLayout)]
#[repr(C)]
pub(crate) struct TickOut {
    pub(crate) command: Command,
    pub(crate) sample: SampleMsg,
}

/// The inputs of tick k as bytes.
pub(crate) fn encode_in(k: u64, own: Option<&VehicleState>, inbox: &[Delivery]) -> Vec<u8> {
    let head = TickIn {
        tick: k,
        has_own: own.is_some() as u32,
        deliveries: inbox.len() as u32,
        own: own.copied().unwrap_or(VehicleState {
            id: 0,
            dof: 0,
            eta: [0.0; 6],
            nu: [0.0; 6],
        }),
    };
    let mut out = Vec::with_capacity(size_of::<TickIn>() + size_of_val(inbox));
    out.extend_from_slice(head.as_bytes());
    out.extend_from_slice(inbox.as_bytes());
    out
}

/// Tick inputs read back: (k, own state, deliveries).
pub(crate) fn decode_in(
    bytes: &[u8],
) -> Result<(u64, Option<VehicleState>, Vec<Delivery>), String> {
    let (head, rest) = TickIn::read_from_prefix(bytes)
        .map_err(|_| format!("a tick message of {} bytes is too short", bytes.len()))?;
    let n = head.deliveries as usize;
    if rest.len() != n * size_of::<Delivery>() {
        return Err(format!(
            "a tick message says {n} deliveries but carries {} bytes of them",
            rest.len()
        ));
    }
    let inbox = rest
        .chunks_exact(size_of::<Delivery>())
        .filter_map(|c| Delivery::read_from_bytes(c).ok())
        .collect();
    Ok((head.tick, (head.has_own == 1).then_some(head.own), inbox))
}

/// An agent's output of tick k as the bytes of a `TickOut`.
pub(crate) fn encode_out(k: u64, id: u32, compute_ns: u32, out: &AgentOutput) -> Vec<u8> {
    TickOut {
        command: Command {
            tick: k,
            id,
            compute_ns,
            tau: out.tau,
            telemetry: out.telemetry,
        },
        sample: SampleMsg {
            tick: k,
            sender: id,
            triggered: out.sample.is_some() as u32,
            sample: out.sample.unwrap_or(crate::roles::agent::EMPTY_SAMPLE),
        },
    }
    .as_bytes()
    .to_vec()
}

/// A `TickOut` read back as the agent's output of its tick.
pub(crate) fn decode_out(bytes: &[u8]) -> Result<(u64, AgentOutput), String> {
    let m = TickOut::read_from_bytes(bytes).map_err(|_| {
        format!(
            "a command message of {} bytes, not {}",
            bytes.len(),
            size_of::<TickOut>()
        )
    })?;
    Ok((
        m.command.tick,
        AgentOutput {
            tau: m.command.tau,
            sample: (m.sample.triggered == 1).then_some(m.sample.sample),
            telemetry: m.command.telemetry,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_protocol::AgentTelemetry;
    use zerocopy::FromZeros;

    fn delivery(seq: u64) -> Delivery {
        let mut d = Delivery::new_zeroed();
        d.sample.seq = seq;
        d.sample.eta[0] = seq as f64 + 0.25;
        d
    }

    #[test]
    fn the_messages_have_the_layouts_the_protocol_gives() {
        // docs/protocol.md §8.2 (and `python/shoal/remote.py`'s mirror of TickIn).
        assert_eq!((size_of::<TickIn>(), align_of::<TickIn>()), (120, 8));
        assert_eq!(std::mem::offset_of!(TickIn, own), 16);
        assert_eq!(size_of::<TickOut>(), 208 + 296);
        assert_eq!(std::mem::offset_of!(TickOut, sample), 208);
    }

    #[test]
    fn tick_inputs_come_back_as_they_were_sent() {
        let own = VehicleState {
            id: 2,
            dof: 3,
            eta: [1.0, -2.0, 0.5, 0.0, 0.0, 0.0],
            nu: [0.1, 0.2, 0.3, 0.0, 0.0, 0.0],
        };
        let inbox = [delivery(3), delivery(9)];
        let bytes = encode_in(41, Some(&own), &inbox);
        assert_eq!(bytes.len(), size_of::<TickIn>() + 2 * size_of::<Delivery>());
        assert_eq!(decode_in(&bytes), Ok((41, Some(own), inbox.to_vec())));
        assert_eq!(decode_in(&encode_in(7, None, &[])), Ok((7, None, vec![])));
        // A message cut short, or one whose count disagrees with its length, is refused.
        assert!(decode_in(&bytes[..bytes.len() - 1]).is_err());
        assert!(decode_in(&bytes[..10]).is_err());
    }

    #[test]
    fn an_output_comes_back_with_its_sample_only_when_it_triggered() {
        let mut out = AgentOutput {
            tau: [1.5, -3.0, 0.25, 0.0, 0.0, 0.0],
            sample: None,
            telemetry: AgentTelemetry::NONE,
        };
        out.telemetry.sigma = 0.125;
        let (k, back) = decode_out(&encode_out(12, 2, 900, &out)).expect("decodes");
        assert_eq!(
            (k, back.tau, back.sample, back.telemetry),
            (12, out.tau, None, out.telemetry)
        );
        out.sample = Some(delivery(5).sample);
        let (_, back) = decode_out(&encode_out(13, 2, 900, &out)).expect("decodes");
        assert_eq!(back.sample, out.sample);
        assert!(decode_out(&[0u8; 16]).is_err());
    }
}
