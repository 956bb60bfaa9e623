//! The output's per-command path allocates nothing in steady state: the stage (vetting, the
//! batch, the feedback) driving a real b-CAP link (variable and slave mode) against the
//! in-process simulated RC8. The counting allocator counts the calling thread only, so the
//! controller's own threads do not count; connecting (a thread, the handles) is before the
//! count and may allocate.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dynreg_bb::clock::now_ns;
use dynreg_bcap::Transport;
use dynreg_config::CellConfig;
use dynreg_denso_output::link::{
    BcapSettings, LinkState, RobotLink, SlaveLink, SlaveSettings, VariableLink, VariableSettings,
};
use dynreg_denso_output::stage::{Event, OutputSettings, OutputStage, StageOutput};
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose, pose_to_denso_p};
use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose;
use dynreg_messages::{Command, OutputMode, OutputStatus};
use dynreg_sim_rc8::{SimConfig, SimController};
use dynreg_testkit::alloc::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

const WARM: usize = 100;
const COUNTED: usize = 300;

fn cell() -> CellConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    CellConfig::load(&path).unwrap()
}

fn bcap(addr: SocketAddr) -> BcapSettings {
    let mut b = BcapSettings::new(&addr.to_string());
    b.transport = Transport::Tcp;
    b.timeout = Duration::from_millis(500);
    b
}

/// The commands a tracking gate would send: a slow 0.5 mm wobble in X around `home` (well
/// inside every step and speed bound), with the joints of the arm's own figure.
fn commands(cell: &CellConfig, home: &DensoP, q_home: &[f64; 6], n: usize) -> Vec<Command> {
    let ik = RobotIk::new(cell.robot_chain()).unwrap();
    let mut q = *q_home;
    (0..n)
        .map(|k| {
            let t = k as f64 * 2e-3;
            let p = DensoP {
                x_mm: home.x_mm + 0.5 * (t * std::f64::consts::TAU).sin(),
                ..*home
            };
            let flange = denso_p_to_pose(&p).unwrap();
            let sol = ik.solve_nearest(&flange, &q).unwrap();
            q = sol.q;
            let p = pose_to_denso_p(&flange, sol.fig);
            let mut c = Command {
                motion_allowed: 1,
                T_D0_D6: pose::to_rows(&flange),
                p_denso: [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg],
                fig: sol.fig,
                q_robot_rad: sol.q,
                command_count: k as u64 + 1,
                ..Command::default()
            };
            c.header.seq = k as u64 + 1;
            c.header.session = 7;
            c
        })
        .collect()
}

/// Runs the stage with `link` against `sim`; returns (allocations counted, commands sent and
/// acknowledged in the counted part).
fn run(
    cell: &CellConfig,
    output: OutputMode,
    sim: &SimController,
    link: &mut dyn RobotLink,
) -> (usize, usize) {
    let mut config = cell.output.clone();
    config.mode.0 = output;
    let mut stage = OutputStage::new(OutputSettings::from_config(cell, &config).unwrap());
    let mut out = StageOutput::with_capacity(8);
    stage.start(link, &now_ns, &mut out);
    let deadline = Instant::now() + Duration::from_secs(5);
    while !(link.state() == LinkState::Up && link.actual().is_some()) {
        assert!(Instant::now() < deadline, "not connected");
        stage.on_wake(link, &now_ns, &mut out);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        matches!(out.events[..], [Event::Connected]),
        "{:?}",
        out.events
    );
    out.events.clear();
    out.feedback.clear();
    let home = link.actual().unwrap();
    let batch = commands(cell, &home.p, &sim.joints(), WARM + COUNTED);
    let mut sent = 0;
    let mut before = 0;
    for (k, c) in batch.iter().enumerate() {
        if k == WARM {
            sent = 0;
            before = allocations();
        }
        let mut c = *c;
        c.header.timeline.t_gate_send_ns = now_ns();
        // Now and then two commands in one wake-up: the older is superseded.
        let pair;
        let wake: &[Command] = if k % 7 == 3 {
            let mut older = c;
            older.command_count -= 1;
            pair = [older, c];
            &pair
        } else {
            std::slice::from_ref(&c)
        };
        stage.on_wake(link, &now_ns, &mut out);
        stage.on_commands(link, wake, &now_ns, &mut out);
        stage.on_idle(link, &now_ns, &mut out);
        for fb in &out.feedback {
            assert_eq!(fb.refusal, 0, "refused at {k}: {fb:?}");
            assert_eq!(fb.status, OutputStatus::Ok.code(), "at {k}");
            sent += usize::from(fb.header.timeline.t_out_ack_ns != 0);
        }
        out.feedback.clear();
        assert!(out.events.is_empty(), "at {k}: {:?}", out.events);
        std::thread::sleep(Duration::from_millis(2));
    }
    let allocated = allocations() - before;
    stage.final_hold(link, &now_ns, &mut out);
    link.shutdown();
    (allocated, sent)
}

#[test]
fn the_variable_link_path_allocates_nothing() {
    let cell = cell();
    let sim = SimController::new(SimConfig::from_cell(&cell)).unwrap();
    let srv = sim.serve_tcp("127.0.0.1:0".parse().unwrap()).unwrap();
    let mut link = VariableLink::new(VariableSettings {
        bcap: bcap(srv.local_addr()),
        variable: cell.output.variable.clone(),
        feedback_every: cell.output.feedback_every,
    });
    let (allocated, sent) = run(&cell, OutputMode::Variable, &sim, &mut link);
    // Every wake-up's newest command went out (the pose read back every 4th).
    assert!(sent >= COUNTED, "{sent} sent");
    assert_eq!(
        allocated, 0,
        "{COUNTED} commands allocated {allocated} times"
    );
}

#[test]
fn the_slave_link_path_allocates_nothing() {
    let cell = cell();
    let sim = SimController::new(SimConfig::from_cell(&cell)).unwrap();
    let srv = sim.serve_tcp("127.0.0.1:0".parse().unwrap()).unwrap();
    let mut link = SlaveLink::new(SlaveSettings {
        bcap: bcap(srv.local_addr()),
        mode_word: cell.output.slave_mode as i32,
        cycle: Duration::from_millis(u64::from(cell.output.slave_cycle_ms)),
        slave_timeout: Some(Duration::from_millis(500)),
    });
    let (allocated, sent) = run(&cell, OutputMode::Slave, &sim, &mut link);
    // One slvMove per 8 ms cycle: about a quarter of the 2 ms commands.
    assert!(sent > COUNTED / 8, "{sent} sent");
    assert_eq!(
        allocated, 0,
        "{COUNTED} commands allocated {allocated} times"
    );
}
