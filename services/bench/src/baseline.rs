//! One baseline chain for one round: `dynreg-bench-udp` as sink, two relays and source,
//! started downstream first so that each knows where to send.

use dynreg_runtime::realtime::RT_PRIORITY_ENV;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::error::{BenchError, io};
use crate::procs;
use crate::trace::Trace;
use crate::udp;

/// The baseline's processes, in chain order.
pub const STAGES: [&str; 4] = ["source", "relay-1", "relay-2", "sink"];

/// A running chain.
pub struct UdpChain {
    /// `(name, process)` in [`STAGES`] order.
    children: Vec<(&'static str, Child)>,
    dir: PathBuf,
}

fn read_port(child: &mut Child, name: &str) -> Result<u16, BenchError> {
    let stdout = child
        .stdout
        .take()
        .ok_or_else(|| BenchError::Step(format!("baseline {name}: no stdout")))?;
    let mut line = String::new();
    let _ = BufReader::new(stdout).read_line(&mut line);
    line.trim()
        .strip_prefix("port ")
        .and_then(|p| p.parse().ok())
        .ok_or_else(|| {
            BenchError::Step(format!(
                "baseline {name} did not announce its port (said {line:?})"
            ))
        })
}

impl UdpChain {
    /// Starts the chain in `dir` (records and logs there): `seconds` of samples every
    /// `period_us`, each process scheduled by the `[realtime]` of `config` (the pipeline's
    /// configuration), so that both chains run on the same CPUs at the same priorities.
    pub fn start(
        udp_bin: &Path,
        config: &Path,
        dir: &Path,
        period_us: u32,
        seconds: f64,
    ) -> Result<UdpChain, BenchError> {
        if !udp_bin.is_file() {
            return Err(BenchError::Missing(udp_bin.to_owned()));
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let [joints, target, command] = udp::hop_sizes();
        let mut chain = UdpChain {
            children: Vec::new(),
            dir: dir.to_owned(),
        };
        let log = |name: &str| -> Result<Stdio, BenchError> {
            let path = dir.join(format!("{name}.log"));
            Ok(std::fs::File::create(&path).map_err(io(&path))?.into())
        };
        let mut start = |name: &'static str,
                         args: Vec<String>,
                         announces: bool|
         -> Result<Option<u16>, BenchError> {
            let mut c = Command::new(udp_bin);
            // The priority of the pipeline stage in its place, so that the two chains are
            // compared at the same priority (both real-time, or neither: `[realtime]`,
            // `DYNREG_REALTIME`).
            c.env(RT_PRIORITY_ENV, udp::stand_in_for(name).to_string());
            c.arg("--config").arg(config);
            c.args(&args)
                .stdin(Stdio::null())
                .stdout(if announces {
                    Stdio::piped()
                } else {
                    log(name)?
                })
                .stderr(log(&format!("{name}.err"))?);
            let mut child = procs::spawn(&mut c)?;
            let port = if announces {
                Some(read_port(&mut child, name)?)
            } else {
                None
            };
            chain.children.push((name, child));
            Ok(port)
        };
        let sink_record = dir.join("sink.txt").display().to_string();
        let source_record = dir.join("source.txt").display().to_string();
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let p_sink = start("sink", s(&["sink", "--record", &sink_record]), true)?.unwrap_or(0);
        let p2 = start(
            "relay-2",
            s(&[
                "relay",
                "--to",
                &p_sink.to_string(),
                "--size",
                &command.to_string(),
            ]),
            true,
        )?
        .unwrap_or(0);
        let p1 = start(
            "relay-1",
            s(&[
                "relay",
                "--to",
                &p2.to_string(),
                "--size",
                &target.to_string(),
            ]),
            true,
        )?
        .unwrap_or(0);
        start(
            "source",
            s(&[
                "source",
                "--to",
                &p1.to_string(),
                "--size",
                &joints.to_string(),
                "--period-us",
                &period_us.to_string(),
                "--seconds",
                &seconds.to_string(),
                "--record",
                &source_record,
            ]),
            false,
        )?;
        // Chain order for reporting.
        chain.children.reverse();
        Ok(chain)
    }

    /// `(name, pid)` of every process, in chain order.
    pub fn pids(&self) -> Vec<(&'static str, u32)> {
        self.children.iter().map(|(n, c)| (*n, c.id())).collect()
    }

    /// Waits for the chain to end by itself (the source's time is up) and reads its trace.
    pub fn finish(mut self, limit: Duration) -> Result<Trace, BenchError> {
        for (name, child) in self.children.iter_mut() {
            match procs::wait_for(child, limit)? {
                Some(status) if status.success() => {}
                Some(status) => {
                    return Err(BenchError::Step(format!(
                        "baseline {name} failed ({status}); see {}",
                        self.dir.join(format!("{name}.err.log")).display()
                    )));
                }
                None => {
                    return Err(BenchError::Step(format!(
                        "baseline {name} did not finish within {} s",
                        limit.as_secs()
                    )));
                }
            }
        }
        let source = self.dir.join("source.txt");
        let sink = self.dir.join("sink.txt");
        let source_text = std::fs::read_to_string(&source).map_err(io(&source))?;
        let sink_text = std::fs::read_to_string(&sink).map_err(io(&sink))?;
        Ok(udp::trace_of((&source, &source_text), (&sink, &sink_text))?)
    }
}

impl Drop for UdpChain {
    fn drop(&mut self) {
        for (_, child) in self.children.iter_mut() {
            procs::kill(child);
        }
    }
}
