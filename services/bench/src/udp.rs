//! The baseline: a chain of the pipeline's shape written with plain blocking UDP on
//! loopback. A source stamps `CLOCK_MONOTONIC` on an absolute-deadline clock (the
//! acquisition's `PeriodicClock`), two relays forward, a sink stamps the arrival: 4
//! processes, 3 hops, each hop carrying the size of the pipeline's payload on that hop
//! (`JointSample`, `Target`, `Command`).
//!
//! A packet starts with the sample's `seq` and `t_sample_ns` (little-endian u64s); the rest
//! is zeros up to the hop's size. `seq == END_SEQ` ends the chain: every process forwards it
//! and exits, the source and the sink writing their records first.

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::Duration;

use dynreg_messages::{Command, JointSample, Target};
use dynreg_runtime::clock::{PeriodicClock, now_ns};

use crate::trace::{Arrived, Sent, Trace};

/// The sequence number that ends the chain.
pub const END_SEQ: u64 = u64::MAX;

/// Bytes of the header every packet starts with.
pub const HEADER_BYTES: usize = 16;

/// The payload size of each hop, as the pipeline's: joints, target, command.
pub fn hop_sizes() -> [usize; 3] {
    [
        size_of::<JointSample>(),
        size_of::<Target>(),
        size_of::<Command>(),
    ]
}

/// A relay or sink that hears nothing for this long gives up (the source died).
pub const SILENCE_LIMIT: Duration = Duration::from_secs(10);

/// What a packet says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Packet {
    /// A sample.
    Sample {
        /// Its number.
        seq: u64,
        /// The source's stamp.
        t_sample_ns: u64,
    },
    /// The end of the run.
    End,
    /// Shorter than the header: not ours.
    Garbled,
}

/// Writes the header into the start of `buf` (at least [`HEADER_BYTES`] long).
pub fn encode(buf: &mut [u8], seq: u64, t_sample_ns: u64) {
    buf[..8].copy_from_slice(&seq.to_le_bytes());
    buf[8..16].copy_from_slice(&t_sample_ns.to_le_bytes());
}

/// Reads a packet.
pub fn decode(buf: &[u8]) -> Packet {
    if buf.len() < HEADER_BYTES {
        return Packet::Garbled;
    }
    let word = |i: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&buf[i..i + 8]);
        u64::from_le_bytes(b)
    };
    match word(0) {
        END_SEQ => Packet::End,
        seq => Packet::Sample {
            seq,
            t_sample_ns: word(8),
        },
    }
}

/// Why a chain process failed.
#[derive(Debug, thiserror::Error)]
pub enum UdpError {
    /// A socket call failed.
    #[error("{what}: {source}")]
    Socket {
        /// Which call.
        what: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// Nothing arrived for [`SILENCE_LIMIT`].
    #[error("no packet for {} s (is the source running?)", SILENCE_LIMIT.as_secs())]
    Silent,
    /// The record could not be written.
    #[error("{path}: cannot write the record: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The pipeline's configuration, whose `[realtime]` schedules the chain, was refused.
    #[error("{0}")]
    Config(String),
    /// A record line is not `seq t_sample_ns [t_end_ns]`.
    #[error("{path}: line {line}: expected numbers \"seq t_sample_ns [t_end_ns]\"")]
    BadRecord {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
    },
}

fn socket(what: &'static str) -> impl FnOnce(std::io::Error) -> UdpError {
    move |source| UdpError::Socket { what, source }
}

/// Binds a receiving socket on loopback (any free port) and prints `port N` on stdout, which
/// the runner reads to wire the upstream process to it.
pub fn bind_and_announce() -> Result<UdpSocket, UdpError> {
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(socket("bind 127.0.0.1:0"))?;
    sock.set_read_timeout(Some(SILENCE_LIMIT))
        .map_err(socket("set the read timeout"))?;
    let port = sock.local_addr().map_err(socket("local address"))?.port();
    let mut out = std::io::stdout().lock();
    writeln!(out, "port {port}")
        .and_then(|_| out.flush())
        .map_err(socket("announce the port"))?;
    Ok(sock)
}

fn sender(to: u16) -> Result<UdpSocket, UdpError> {
    let sock = UdpSocket::bind("127.0.0.1:0").map_err(socket("bind the sender"))?;
    sock.connect(SocketAddr::from(([127, 0, 0, 1], to)))
        .map_err(socket("connect the sender"))?;
    Ok(sock)
}

fn recv(sock: &UdpSocket, buf: &mut [u8]) -> Result<usize, UdpError> {
    loop {
        match sock.recv(buf) {
            Ok(n) => return Ok(n),
            // A socket with a receive timeout is not restarted after a signal (signal(7)):
            // strace attaching or detaching interrupts it.
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(recv_error(e)),
        }
    }
}

fn recv_error(e: std::io::Error) -> UdpError {
    match e {
        e if matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ) =>
        {
            UdpError::Silent
        }
        source => UdpError::Socket {
            what: "recv",
            source,
        },
    }
}

/// The source: `seconds` of samples every `period_ns`, `size` bytes each, to port `to`;
/// then the end marker; then its record (`seq t_sample_ns` per line) into `record`.
pub fn run_source(
    to: u16,
    size: usize,
    period_ns: u64,
    seconds: f64,
    record: &Path,
) -> Result<(), UdpError> {
    let sock = sender(to)?;
    let mut buf = vec![0u8; size.max(HEADER_BYTES)];
    let start = now_ns();
    let stop = start + (seconds * 1e9) as u64;
    let mut clock = PeriodicClock::new(period_ns, start);
    let mut sent: Vec<(u64, u64)> =
        Vec::with_capacity((seconds * 1e9 / period_ns as f64) as usize + 16);
    let mut seq = 0u64;
    loop {
        let tick = clock.wait_next();
        if tick.deadline_ns >= stop {
            break;
        }
        seq += 1;
        let t = now_ns();
        encode(&mut buf, seq, t);
        // A refused send (the next process is not up yet, or gone) loses this sample: the
        // sink's record shows it.
        let _ = sock.send(&buf);
        sent.push((seq, t));
    }
    encode(&mut buf, END_SEQ, 0);
    for _ in 0..3 {
        let _ = sock.send(&buf);
        std::thread::sleep(Duration::from_millis(2));
    }
    write_record(record, sent.iter().map(|(s, t)| format!("{s} {t}")))
}

/// A relay: forwards every packet from its socket to port `to`, resized to `size`.
pub fn run_relay(sock: &UdpSocket, to: u16, size: usize) -> Result<(), UdpError> {
    let out = sender(to)?;
    let mut input = vec![0u8; 65536];
    let mut output = vec![0u8; size.max(HEADER_BYTES)];
    loop {
        let n = recv(sock, &mut input)?;
        match decode(&input[..n]) {
            Packet::Garbled => continue,
            Packet::End => {
                encode(&mut output, END_SEQ, 0);
                let _ = out.send(&output);
                return Ok(());
            }
            Packet::Sample { seq, t_sample_ns } => {
                encode(&mut output, seq, t_sample_ns);
                let _ = out.send(&output);
            }
        }
    }
}

/// The sink: stamps each sample's arrival; at the end marker writes
/// `seq t_sample_ns t_arrival_ns` per line into `record`.
pub fn run_sink(sock: &UdpSocket, record: &Path) -> Result<(), UdpError> {
    let mut input = vec![0u8; 65536];
    let mut got: Vec<(u64, u64, u64)> = Vec::with_capacity(1 << 16);
    loop {
        let n = recv(sock, &mut input)?;
        let t = now_ns();
        match decode(&input[..n]) {
            Packet::Garbled => continue,
            Packet::End => break,
            Packet::Sample { seq, t_sample_ns } => got.push((seq, t_sample_ns, t)),
        }
    }
    write_record(record, got.iter().map(|(s, a, b)| format!("{s} {a} {b}")))
}

fn write_record(path: &Path, lines: impl Iterator<Item = String>) -> Result<(), UdpError> {
    let mut text = String::new();
    for l in lines {
        text.push_str(&l);
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|source| UdpError::Record {
        path: path.to_owned(),
        source,
    })
}

fn numbers(path: &Path, text: &str, width: usize) -> Result<Vec<Vec<u64>>, UdpError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let v: Option<Vec<u64>> = l.split_whitespace().map(|t| t.parse().ok()).collect();
            v.filter(|v| v.len() == width).ok_or(UdpError::BadRecord {
                path: path.to_owned(),
                line: i + 1,
            })
        })
        .collect()
}

/// The trace of one baseline round from the source's and the sink's records (texts, with
/// their paths for errors).
pub fn trace_of(source: (&Path, &str), sink: (&Path, &str)) -> Result<Trace, UdpError> {
    let sent = numbers(source.0, source.1, 2)?
        .into_iter()
        .map(|v| Sent {
            key: (0, v[0]),
            t_sample_ns: v[1],
        })
        .collect();
    let arrived = numbers(sink.0, sink.1, 3)?
        .into_iter()
        .map(|v| Arrived {
            key: (0, v[0]),
            t_sample_ns: v[1],
            t_end_ns: v[2],
            sent_on: true,
            superseded: false,
        })
        .collect();
    Ok(Trace { sent, arrived })
}

/// The `SCHED_FIFO` priority of the pipeline stage a process of the chain stands in for:
/// the source for the acquisition, relay 1 for registration, relay 2 for the gate, the sink
/// for the output (as `ProcessKind::realtime_priority` gives them).
pub fn stand_in_for(name: &str) -> i32 {
    use dynreg_messages::ProcessKind;
    let kind = match name {
        "source" => ProcessKind::Acquisition,
        "relay-1" => ProcessKind::Registration,
        "relay-2" => ProcessKind::Safety,
        _ => ProcessKind::Output,
    };
    kind.realtime_priority().unwrap_or(1)
}

/// How a process of the chain is scheduled: by the `[realtime]` of the pipeline's
/// configuration `config` (enabled, CPUs, locked memory: the two chains compared on the same
/// CPUs), or by the defaults without one.
pub fn realtime_of(
    config: Option<&Path>,
) -> Result<dynreg_config::realtime::RealtimeConfig, UdpError> {
    match config {
        Some(path) => dynreg_config::CellConfig::load(path)
            .map(|c| c.realtime)
            .map_err(|e| UdpError::Config(e.to_string())),
        None => Ok(dynreg_config::realtime::RealtimeConfig::default()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_packet_carries_seq_and_stamp_and_the_end_marker() {
        let mut buf = vec![0u8; 248];
        encode(&mut buf, 42, 123_456_789);
        assert_eq!(
            decode(&buf),
            Packet::Sample {
                seq: 42,
                t_sample_ns: 123_456_789
            }
        );
        encode(&mut buf, END_SEQ, 0);
        assert_eq!(decode(&buf), Packet::End);
        assert_eq!(decode(&buf[..15]), Packet::Garbled);
    }

    #[test]
    fn hops_carry_the_pipelines_payload_sizes() {
        let [j, t, c] = hop_sizes();
        assert_eq!(j, size_of::<JointSample>());
        assert!(j >= HEADER_BYTES && t > j && c > HEADER_BYTES);
    }

    #[test]
    fn records_read_back_as_a_trace_and_bad_lines_are_named() {
        let p = Path::new("x");
        let t = trace_of((p, "1 100\n2 200\n3 300\n"), (p, "1 100 150\n3 300 390\n")).unwrap();
        assert_eq!(t.sent.len(), 3);
        assert_eq!(t.arrived[1].key, (0, 3));
        assert_eq!(t.arrived[1].t_end_ns, 390);
        let r = t.window(crate::trace::Window {
            start_ns: 0,
            end_ns: 1000,
        });
        assert_eq!((r.expected, r.delivered, r.lost), (3, 2, 1));
        let e = trace_of((p, "1 100\n2\n"), (p, "")).unwrap_err();
        assert!(matches!(e, UdpError::BadRecord { line: 2, .. }), "{e}");
    }

    #[test]
    fn each_stand_in_has_the_priority_of_the_stage_in_its_place() {
        use dynreg_messages::ProcessKind;
        let p = |k: ProcessKind| k.realtime_priority().unwrap();
        assert_eq!(stand_in_for("source"), p(ProcessKind::Acquisition));
        assert_eq!(stand_in_for("relay-1"), p(ProcessKind::Registration));
        assert_eq!(stand_in_for("relay-2"), p(ProcessKind::Safety));
        assert_eq!(stand_in_for("sink"), p(ProcessKind::Output));
    }

    #[test]
    fn the_chain_is_scheduled_by_the_pipelines_realtime_section() {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        let dir = std::env::temp_dir().join(format!("udp-realtime-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pinned = dir.join("dynreg.toml");
        let text = std::fs::read_to_string(&shipped).unwrap();
        std::fs::write(&pinned, format!("{text}\n[realtime]\ncpus = [1]\n")).unwrap();
        // The profile is found relative to the configuration's folder.
        std::os::unix::fs::symlink(
            shipped.parent().unwrap().join("profiles"),
            dir.join("profiles"),
        )
        .unwrap();
        assert_eq!(realtime_of(Some(&pinned)).unwrap().cpus, vec![1]);
        assert!(realtime_of(Some(&shipped)).unwrap().cpus.is_empty());
        assert_eq!(
            realtime_of(None).unwrap(),
            dynreg_config::realtime::RealtimeConfig::default()
        );
        let missing = realtime_of(Some(&dir.join("none.toml"))).unwrap_err();
        assert!(missing.to_string().contains("none.toml"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
