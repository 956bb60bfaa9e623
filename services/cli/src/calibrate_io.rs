//! What `dynreg calibrate`'s commands share: where the measurements come from (a running
//! set or a recording), the digitizer model they are read with, the configuration and the
//! calibration file written.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use dynreg_calibration::file::{self, CalibrationFile};
use dynreg_calibration::pointer::Pointer;
use dynreg_config::CellConfig;
use dynreg_messages::model::chain_from_model;
use dynreg_messages::service::Topic;
use dynreg_messages::{DigitizerModel, Feedback, JointSample, MAX_JOINTS};
use dynreg_recording::read::{Entry, RecordingReader};
use dynreg_runtime::Ports;

use crate::instance_args::InstanceArgs;

/// Where the measurements come from: `--recording FILE`, or live from a running set.
#[derive(Debug, Clone, clap::Args)]
pub struct SourceArgs {
    /// Read the measurements from this recording instead of a running set.
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    #[command(flatten)]
    pub instance: InstanceArgs,
}

impl SourceArgs {
    pub fn describe(&self) -> anyhow::Result<String> {
        Ok(match &self.recording {
            Some(r) => format!("recording {}", r.display()),
            None => format!("live, instance {}", self.instance.instance()?),
        })
    }
}

/// The configuration and the output path (default: `calibration/NAME.toml` beside it).
pub fn load_config(config: &Path) -> anyhow::Result<CellConfig> {
    Ok(CellConfig::load(config)?)
}

pub fn output_path(config: &CellConfig, out: Option<&Path>, name: &str) -> PathBuf {
    match out {
        Some(p) => p.to_owned(),
        None => config.resolve(Path::new(&format!("calibration/{name}.toml"))),
    }
}

/// Writes the file and says how the configuration uses it.
pub fn write(
    config: &CellConfig,
    path: &Path,
    file: &CalibrationFile,
    key: &str,
) -> anyhow::Result<()> {
    file::save(path, file)?;
    println!("wrote {} ({})", path.display(), file.summary());
    let dir = config.file().parent().unwrap_or_else(|| Path::new(""));
    let rel = path.strip_prefix(dir).unwrap_or(path);
    println!(
        "use it: [calibration] {key} = {:?} in {}",
        rel.display().to_string(),
        config.file().display()
    );
    Ok(())
}

/// One joint sample read with its session's model.
#[derive(Debug, Clone)]
pub struct ModelledSample {
    pub q: [f64; MAX_JOINTS],
    pub buttons: u32,
    pub model_id: u64,
    /// Index into [`Digitizer::pointers`].
    pub pointer: usize,
}

/// The digitizer's models as they arrive, one pointer per model.
#[derive(Debug, Default)]
pub struct Digitizer {
    sessions: Vec<(u64, usize)>,
    pub pointers: Vec<(u64, Pointer)>,
    stylus_tip: Option<nalgebra::Vector3<f64>>,
    pub skipped_without_model: u64,
}

impl Digitizer {
    pub fn new(config: &CellConfig) -> Self {
        let stylus_tip = config.calibration.stylus_tip().map(|a| {
            let t = a.file.transform.translation_mm;
            nalgebra::Vector3::new(t[0], t[1], t[2])
        });
        Self {
            stylus_tip,
            ..Self::default()
        }
    }

    pub fn on_model(&mut self, m: &DigitizerModel) -> anyhow::Result<()> {
        let chain = chain_from_model(m).context("a digitizer model")?;
        let encoded: Vec<bool> = m.counts_per_rev[..m.n_joints as usize]
            .iter()
            .map(|&c| c > 0)
            .collect();
        let index = match self.pointers.iter().position(|(id, _)| *id == m.model_id) {
            Some(i) => i,
            None => {
                let pointer = Pointer::new(&chain, &encoded, self.stylus_tip)?;
                self.pointers.push((m.model_id, pointer));
                self.pointers.len() - 1
            }
        };
        self.sessions.retain(|(s, _)| *s != m.header.session);
        self.sessions.push((m.header.session, index));
        Ok(())
    }

    pub fn on_joints(&mut self, s: &JointSample) -> Option<ModelledSample> {
        let Some(&(_, pointer)) = self.sessions.iter().find(|(x, _)| *x == s.header.session) else {
            self.skipped_without_model += 1;
            return None;
        };
        let mut q = [0.0; MAX_JOINTS];
        let n = (s.n_joints as usize).min(MAX_JOINTS);
        q[..n].copy_from_slice(&s.q_rad[..n]);
        Some(ModelledSample {
            q,
            buttons: s.buttons,
            model_id: self.pointers[pointer].0,
            pointer,
        })
    }

    pub fn pointer(&self, s: &ModelledSample) -> &Pointer {
        &self.pointers[s.pointer].1
    }

    /// The one model of the measurements (several: the arm changed mid-way, refused).
    pub fn single_model(&self) -> anyhow::Result<u64> {
        match self.pointers.as_slice() {
            [(id, _)] => Ok(*id),
            [] => bail!("no digitizer model in the input (is acquisition running?)"),
            more => bail!(
                "{} digitizer models in the input: measure with one arm and one table",
                more.len()
            ),
        }
    }
}

/// What a reader of the measurements is told per item; returning false stops reading.
pub trait Sink {
    fn joints(&mut self, digitizer: &mut Digitizer, s: &JointSample) -> bool {
        let _ = (digitizer, s);
        true
    }
    fn feedback(&mut self, f: &Feedback) -> bool {
        let _ = f;
        true
    }
}

/// Reads the measurements into `sink`: the whole recording, or live until the sink says
/// stop or `timeout` passes.
pub fn read(
    source: &SourceArgs,
    config: &CellConfig,
    timeout: Duration,
    sink: &mut dyn Sink,
) -> anyhow::Result<Digitizer> {
    let mut digitizer = Digitizer::new(config);
    match &source.recording {
        Some(path) => {
            for entry in RecordingReader::open(path)? {
                let go = match entry? {
                    Entry::Digitizer(m) => {
                        digitizer.on_model(&m.payload)?;
                        true
                    }
                    Entry::Joints(j) => sink.joints(&mut digitizer, &j.payload),
                    Entry::Feedback(f) => sink.feedback(&f.payload),
                    _ => true,
                };
                if !go {
                    break;
                }
            }
        }
        None => {
            let instance = source.instance.instance()?;
            let ports = Ports::new(instance, &format!("calibrate-{}", std::process::id()))?;
            let models = ports.polled_subscriber::<DigitizerModel>(Topic::Digitizer, 16)?;
            let joints = ports.polled_subscriber::<JointSample>(Topic::Joints, 1024)?;
            let feedback = ports.polled_subscriber::<Feedback>(Topic::Feedback, 1024)?;
            let start = Instant::now();
            let mut go = true;
            while go && start.elapsed() < timeout {
                let mut model_error = None;
                models.drain(|m| {
                    if let Err(e) = digitizer.on_model(m) {
                        model_error = Some(e);
                    }
                })?;
                if let Some(e) = model_error {
                    return Err(e);
                }
                joints.drain(|j| {
                    if go {
                        go = sink.joints(&mut digitizer, j);
                    }
                })?;
                feedback.drain(|f| {
                    if go {
                        go = sink.feedback(f);
                    }
                })?;
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    Ok(digitizer)
}
