//! The fuzzing entry points: the packet decoder on arbitrary bytes, and the session driver
//! against an arm that answers with arbitrary bytes. Neither panics on any input; the
//! cargo-fuzz targets (fuzz/) and the proptests (tests/fuzz_corpus.rs) call them.

use std::collections::VecDeque;
use std::time::Duration;

use crate::protocol::{DataPacket, DataRequest};
use crate::{ArmInfo, HciError, Microscribe, PacketDecoder, Timeouts, Transport};

/// What the decoders made of the bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecodeOutcome {
    /// Packets the accept-any decoder ([`PacketDecoder::new`]) delivered.
    pub packets_any: u64,
    /// Bytes it discarded.
    pub discarded_any: u64,
    /// Packets the streaming decoder ([`PacketDecoder::expecting`] 0x23) delivered.
    pub packets_streamed: u64,
    /// Bytes it discarded.
    pub discarded_streamed: u64,
}

/// A broken promise of the decoder: what the fuzz target turns into a crash.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Inconsistency {
    /// Bytes in packets + discarded + pending differ from the bytes fed.
    #[error("{decoder}: {accounted} bytes accounted for, {fed} fed")]
    Accounting {
        /// Which decoder.
        decoder: &'static str,
        /// Packet bytes + discarded + pending.
        accounted: u64,
        /// Bytes fed.
        fed: u64,
    },
    /// The discards reported on packets (plus those pending) differ from the total.
    #[error("{decoder}: {reported} discarded bytes reported on packets, {total} discarded")]
    DiscardReport {
        /// Which decoder.
        decoder: &'static str,
        /// Sum of `discarded_before` plus pending discards.
        reported: u64,
        /// `discarded_total`.
        total: u64,
    },
    /// A delivered field is outside its wire width.
    #[error("{decoder}: packet {index} has a field outside its width: {packet:?}")]
    FieldWidth {
        /// Which decoder.
        decoder: &'static str,
        /// The packet's index.
        index: u64,
        /// The packet.
        packet: DataPacket,
    },
    /// A delivered packet does not decode to itself once encoded again.
    #[error("{decoder}: packet {index} does not survive encode/decode: {packet:?}")]
    RoundTrip {
        /// Which decoder.
        decoder: &'static str,
        /// The packet's index.
        index: u64,
        /// The packet.
        packet: DataPacket,
    },
    /// The streaming decoder delivered a packet of another layout.
    #[error("packet {index} answers {request:?}, not the streamed request")]
    WrongLayout {
        /// The packet's index.
        index: u64,
        /// Its request.
        request: DataRequest,
    },
    /// A sample of the session driver breaks its own contract.
    #[error("sample {index}: {what}")]
    Sample {
        /// The sample's index.
        index: usize,
        /// What was wrong.
        what: &'static str,
    },
}

/// Feeds `data` to both decoders and checks what they promise: every byte is in a packet,
/// discarded or pending; every discard is reported; fields fit their widths; a delivered
/// packet encodes and decodes to itself; the streaming decoder delivers its layout only.
pub fn fuzz_decode(data: &[u8]) -> Result<DecodeOutcome, Inconsistency> {
    let (packets_any, discarded_any) = check_decoder("any", PacketDecoder::new(), data, None)?;
    let streamed = DataRequest::TIMESTAMPED_SIX;
    let (packets_streamed, discarded_streamed) = check_decoder(
        "streamed",
        PacketDecoder::expecting(streamed),
        data,
        Some(streamed),
    )?;
    Ok(DecodeOutcome {
        packets_any,
        discarded_any,
        packets_streamed,
        discarded_streamed,
    })
}

fn check_decoder(
    decoder: &'static str,
    mut d: PacketDecoder,
    data: &[u8],
    layout: Option<DataRequest>,
) -> Result<(u64, u64), Inconsistency> {
    let mut packet_bytes = 0u64;
    let mut reported = 0u64;
    let mut index = 0u64;
    let mut first_error = None;
    d.feed(data, |p| {
        packet_bytes += p.request.packet_len() as u64;
        reported += p.discarded_before as u64;
        if first_error.is_none() {
            first_error = check_packet(decoder, index, &p, layout).err();
        }
        index += 1;
    });
    if let Some(e) = first_error {
        return Err(e);
    }
    let accounted = packet_bytes + d.discarded_total() + d.pending_len() as u64;
    if accounted != data.len() as u64 {
        return Err(Inconsistency::Accounting {
            decoder,
            accounted,
            fed: data.len() as u64,
        });
    }
    let reported = reported + d.pending_discarded() as u64;
    if reported != d.discarded_total() {
        return Err(Inconsistency::DiscardReport {
            decoder,
            reported,
            total: d.discarded_total(),
        });
    }
    Ok((d.packets_total(), d.discarded_total()))
}

fn check_packet(
    decoder: &'static str,
    index: u64,
    p: &DataPacket,
    layout: Option<DataRequest>,
) -> Result<(), Inconsistency> {
    if let Some(want) = layout
        && p.request != want
    {
        return Err(Inconsistency::WrongLayout {
            index,
            request: p.request,
        });
    }
    let n_analog = p.request.analog.count();
    let widths_ok = p.buttons < 0x80
        && p.timestamp.is_none_or(|t| t < 1 << 14)
        && p.timestamp.is_some() == p.request.timestamp
        && p.angles().iter().all(|&a| a < 1 << 14)
        && p.angles[p.request.angles.count()..].iter().all(|&a| a == 0)
        && p.analog[n_analog..].iter().all(|&a| a == 0)
        && (n_analog < 8 || p.analog[7] & 1 == 0);
    if !widths_ok {
        return Err(Inconsistency::FieldWidth {
            decoder,
            index,
            packet: *p,
        });
    }
    let mut bytes = Vec::with_capacity(p.request.packet_len());
    p.encode(&mut bytes);
    let mut again = PacketDecoder::expecting(p.request);
    let mut back = None;
    again.feed(&bytes, |q| back = Some(q));
    let same = back.is_some_and(|q| {
        q == DataPacket {
            discarded_before: 0,
            ..*p
        }
    });
    if !same || bytes.len() != p.request.packet_len() {
        return Err(Inconsistency::RoundTrip {
            decoder,
            index,
            packet: *p,
        });
    }
    Ok(())
}

/// How a scripted session went.
#[derive(Debug)]
pub struct SessionOutcome {
    /// What the driver read of the arm, when the connect succeeded.
    pub info: Option<ArmInfo>,
    /// Samples delivered (polled and streamed).
    pub samples: usize,
    /// Why the session stopped before the plan was done: the script ran out
    /// ([`HciError::Disconnected`]) or the driver refused what it got; `None` when the plan
    /// was carried out.
    pub end: Option<HciError>,
}

/// The plan byte's fields (the first byte of a session script).
const PLAN_STREAMED: u8 = 0x3F;
const PLAN_POLL_FIRST: u8 = 0x40;
const PLAN_STOP_AND_POLL: u8 = 0x80;

/// Runs the session driver against a scripted arm: `data[0]` is the plan (bits 0..5: streamed
/// samples to read, bit 6: poll one sample before streaming, bit 7: stop streaming and poll
/// once more after it), the rest is what the arm answers as length-prefixed reads (one byte
/// `n`, then `n` bytes that one read returns; `n = 0` is a read that timed out). What the
/// driver writes is ignored. The driver connects and follows the plan until it is done or an
/// error stops it (the script running out is [`HciError::Disconnected`]). Never panics;
/// `Err` is a sample that breaks the driver's contract.
pub fn fuzz_session(data: &[u8]) -> Result<SessionOutcome, Inconsistency> {
    let Some((&plan, script)) = data.split_first() else {
        return Ok(SessionOutcome {
            info: None,
            samples: 0,
            end: Some(ScriptedArm::exhausted("connecting")),
        });
    };
    let timeouts = Timeouts {
        echo: Duration::from_millis(500),
        tries_per_baud: 1,
        reply: Duration::from_millis(500),
        settle: Duration::ZERO,
    };
    let link = ScriptedArm::new(script);
    let mut arm = match Microscribe::connect_with(link, &[115_200], &timeouts) {
        Ok(arm) => arm,
        Err(end) => {
            return Ok(SessionOutcome {
                info: None,
                samples: 0,
                end: Some(end),
            });
        }
    };
    let info = Some(arm.info().clone());
    let mut samples = 0usize;
    let wait = Duration::from_millis(500);
    let end = (|| {
        if plan & PLAN_POLL_FIRST != 0 {
            let s = arm.request_sample(DataRequest::TIMESTAMPED_SIX, wait)?;
            check_sample(samples, &s, &arm).map_err(Stop::Broken)?;
            samples += 1;
        }
        arm.start_streaming(Duration::from_millis(2))?;
        for _ in 0..(plan & PLAN_STREAMED) {
            let s = arm.next_sample(wait)?;
            check_sample(samples, &s, &arm).map_err(Stop::Broken)?;
            samples += 1;
        }
        if plan & PLAN_STOP_AND_POLL != 0 {
            arm.stop_streaming()?;
            let s = arm.request_sample(DataRequest::TIMESTAMPED_SIX, wait)?;
            check_sample(samples, &s, &arm).map_err(Stop::Broken)?;
            samples += 1;
        }
        Ok::<_, Stop>(())
    })();
    let end = match end {
        Ok(()) => None,
        Err(Stop::Hci(end)) => Some(end),
        Err(Stop::Broken(e)) => return Err(e),
    };
    Ok(SessionOutcome { info, samples, end })
}

enum Stop {
    Hci(HciError),
    Broken(Inconsistency),
}

impl From<HciError> for Stop {
    fn from(e: HciError) -> Self {
        Stop::Hci(e)
    }
}

fn check_sample<T: Transport>(
    index: usize,
    s: &crate::ArmSample,
    arm: &Microscribe<T>,
) -> Result<(), Inconsistency> {
    let broken = |what| Err(Inconsistency::Sample { index, what });
    if s.n_angles != 6 {
        return broken("not the six angles asked for");
    }
    if !s.angles().iter().all(|a| a.is_finite()) {
        return broken("a non-finite angle");
    }
    if s.raw_counts.iter().any(|&c| c >= 1 << 14) {
        return broken("a raw count outside 14 bits");
    }
    let cpr = arm.info().counts_per_rev();
    if cpr
        .iter()
        .zip(&s.angles_rad)
        .any(|(&c, &a)| c == 0 && a != 0.0)
    {
        return broken("an angle from an encoder that is not fitted");
    }
    if s.resynced != (s.discarded_bytes > 0) {
        return broken("resynced disagrees with discarded_bytes");
    }
    Ok(())
}

/// An arm whose every read returns the next chunk of a script.
struct ScriptedArm {
    reads: VecDeque<Vec<u8>>,
}

impl ScriptedArm {
    fn new(script: &[u8]) -> Self {
        let mut reads = VecDeque::new();
        let mut rest = script;
        while let Some((&n, tail)) = rest.split_first() {
            let n = usize::from(n).min(tail.len());
            reads.push_back(tail[..n].to_vec());
            rest = &tail[n..];
        }
        ScriptedArm { reads }
    }

    fn exhausted(during: &'static str) -> HciError {
        HciError::Disconnected {
            during,
            message: "end of the script".into(),
        }
    }
}

impl Transport for ScriptedArm {
    fn set_baud(&mut self, _baud: u32) -> Result<(), HciError> {
        Ok(())
    }

    fn write_all(&mut self, _bytes: &[u8]) -> Result<(), HciError> {
        Ok(())
    }

    fn read_some(&mut self, buf: &mut [u8], _timeout: Duration) -> Result<usize, HciError> {
        let Some(mut chunk) = self.reads.pop_front() else {
            return Err(Self::exhausted("reading"));
        };
        let n = chunk.len().min(buf.len());
        buf[..n].copy_from_slice(&chunk[..n]);
        if n < chunk.len() {
            // A read shorter than the chunk leaves the rest for the next read, as a tty does.
            chunk.drain(..n);
            self.reads.push_front(chunk);
        }
        Ok(n)
    }

    fn clear_input(&mut self) -> Result<(), HciError> {
        // The script holds only what the driver read: nothing was waiting to be cleared.
        Ok(())
    }
}
