//! `dynreg calibrate plan`: plan registration. The operator touches each fiducial of the
//! plan file with the stylus, in the file's order, pressing the digitizer's button once per
//! fiducial, then clamps the stylus to the splint's mount and presses once more
//! (docs/calibration.md). The rigid fit CT → M0 and the clamped pose give `T_M6_implant`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::bail;
use dynreg_calibration::file::Kind;
use dynreg_calibration::plan::{self, PlanFile};
use dynreg_calibration::record::{self, Provenance};
use dynreg_calibration::touch::TouchCollector;
use dynreg_messages::JointSample;
use nalgebra::Point3;

use crate::calibrate_io::{self, Digitizer, ModelledSample, Sink, SourceArgs};

/// Touches whose samples scatter more than this moved while the button was held, mm.
const MAX_TOUCH_SCATTER_MM: f64 = 0.5;

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The plan file: `[implant]` and `[[fiducials]]` in the CT frame (docs/calibration.md).
    #[arg(long)]
    plan: PathBuf,
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    #[command(flatten)]
    source: SourceArgs,
    /// Live: how long to wait for all the presses, seconds.
    #[arg(long, default_value_t = 300.0)]
    timeout_s: f64,
    /// Where to write the placement (default: calibration/plan.toml beside the configuration).
    #[arg(long)]
    out: Option<PathBuf>,
}

struct Presses {
    names: Vec<String>,
    wanted: usize,
    collector: TouchCollector,
    /// The newest sample while the button is held (the clamp's pose is the press's last).
    held: Vec<ModelledSample>,
    last_held: Option<ModelledSample>,
    live: bool,
    failed: Option<String>,
}

impl Sink for Presses {
    fn joints(&mut self, digitizer: &mut Digitizer, s: &JointSample) -> bool {
        let Some(m) = digitizer.on_joints(s) else {
            return true;
        };
        let tip = match digitizer.pointer(&m).tip(&m.q) {
            Ok(t) => Some(t),
            Err(e) => {
                self.failed = Some(format!("the stylus tip: {e}"));
                return false;
            }
        };
        let before = self.collector.touches().len();
        if m.buttons != 0 {
            self.last_held = Some(m.clone());
        }
        self.collector.push(m.buttons, tip);
        if self.collector.touches().len() > before {
            if let Some(h) = self.last_held.take() {
                self.held.push(h);
            }
            let done = self.collector.touches().len();
            if self.live {
                match self.names.get(done) {
                    Some(n) => {
                        eprintln!("touched {}; now touch {n} and press", self.names[done - 1])
                    }
                    None if done == self.wanted - 1 => eprintln!(
                        "touched {}; now clamp the stylus to the splint's mount, then press",
                        self.names[done - 1]
                    ),
                    None => eprintln!("clamped"),
                }
            }
        }
        self.collector.touches().len() < self.wanted
    }
}

#[allow(non_snake_case)]
pub fn run(args: PlanArgs) -> anyhow::Result<ExitCode> {
    let config = calibrate_io::load_config(&args.config)?;
    let plan = PlanFile::load(&args.plan)?;
    let names: Vec<String> = plan.fiducials.iter().map(|f| f.name.clone()).collect();
    let live = args.source.recording.is_none();
    if live {
        match names.first() {
            Some(n) => eprintln!("touch {n} with the stylus and press the button"),
            None => bail!("{}: no fiducials", args.plan.display()),
        }
    }
    let mut sink = Presses {
        wanted: names.len() + 1,
        names,
        collector: TouchCollector::default(),
        held: Vec::new(),
        last_held: None,
        live,
        failed: None,
    };
    let digitizer = calibrate_io::read(
        &args.source,
        &config,
        Duration::from_secs_f64(args.timeout_s.max(0.0)),
        &mut sink,
    )?;
    if let Some(e) = sink.failed {
        bail!(e);
    }
    let model = digitizer.single_model()?;
    let Presses {
        collector,
        mut held,
        last_held,
        names,
        ..
    } = sink;
    let touches = collector.finish_input();
    // A press still held when the input ended counts (finish_input closed it).
    if held.len() < touches.len()
        && let Some(h) = last_held
    {
        held.push(h);
    }
    let n = names.len();
    if touches.len() < n + 1 || held.len() < n + 1 {
        bail!(
            "{} button presses, {} needed: one per fiducial ({}), then one with the stylus clamped",
            touches.len(),
            n + 1,
            names.join(", ")
        );
    }
    for (t, name) in touches.iter().zip(&names) {
        if t.scatter_mm > MAX_TOUCH_SCATTER_MM {
            bail!(
                "{name}: the stylus moved {:.2} mm (RMS) while the button was held; touch it again",
                t.scatter_mm
            );
        }
    }
    let clamp = &held[n];
    let T_M0_M6 = digitizer.pointer(clamp).tip_frame(&clamp.q)?;
    let touched: Vec<Point3<f64>> = touches[..n].iter().map(|t| t.point).collect();
    let c = &config.calibration.plan;
    let r = plan::register(&plan, &touched, &T_M0_M6, &c.limits(), &c.rejection())?;
    for (i, name) in names.iter().enumerate() {
        println!(
            "  {name}: residual {:.3} mm{}",
            r.fit.residuals_mm[i],
            if r.fit.inliers[i] { "" } else { " (rejected)" }
        );
    }
    let t = r.T_M6_implant.translation.vector;
    let implant = plan.T_CT_implant().translation.vector;
    println!(
        "plan: T_M6_implant ({:.3}, {:.3}, {:.3}) mm, FRE {:.3} mm over {} fiducials, TRE at the implant ≈ {} (Fitzpatrick, FLE {})",
        t.x,
        t.y,
        t.z,
        r.fit.rms_mm,
        r.fit.kept(),
        r.tre_mm.map_or("n/a".into(), |v| format!("{v:.3} mm")),
        r.fle_mm.map_or("n/a".into(), |v| format!("{v:.3} mm")),
    );
    let provenance = Provenance {
        unix_s: dynreg_bb::clock::unix_now_s(),
        digitizer_model_id: Some(model),
        tool: if digitizer.pointers[0].1.calibrated() {
            "stylus (pivot-calibrated tip)".into()
        } else {
            "stylus (the table's tip)".into()
        },
        source: args.source.describe()?,
        note: format!(
            "plan {}; Umeyama fit of the fiducials CT -> M0, then T_M6_implant = T_M0_M6(clamped)^-1 T_M0_CT T_CT_implant",
            args.plan.display()
        ),
    };
    let ct = plan.points();
    let mut file = record::point_fit(
        Kind::Plan,
        &r.T_M6_implant,
        ("M6", "implant"),
        &r.fit,
        &names,
        &ct,
        &touched,
        &provenance,
    );
    file.quality.tre_mm = r.tre_mm;
    file.quality.fle_mm = r.fle_mm;
    file.quality.tre_target_mm = Some([implant.x, implant.y, implant.z]);
    let path = calibrate_io::output_path(&config, args.out.as_deref(), "plan");
    calibrate_io::write(&config, &path, &file, "T_M6_implant")?;
    Ok(ExitCode::SUCCESS)
}
