//! The sliding speed bound, as properties of the whole stage (scripted link, mock clock):
//! - over ANY window of the output's clock, the commands on the wire are at most
//!   `max_speed × window + max_speed × speed_tolerance` apart (translation; rotation and
//!   joints alike), whatever the send rate (0.25, 0.5, 2 and 8 ms) and whatever the sender
//!   asks for (here: the largest step the per-command rule lets through, every time);
//! - a gate-like stream moving at exactly `max_speed` on the gate's own timeline, delivered
//!   with any delay up to `max_command_age` (late, early, batched; a batch's newest within
//!   one `max_step` of the last sent), is never refused.

mod common;

use common::*;
use dynreg_denso_output::stage::StageOutput;
use dynreg_denso_output::vet::{FLOAT_TOLERANCE_MM, JITTER_ALLOWANCE_NS};
use dynreg_kinematics::pose::translation_distance_mm;
use proptest::prelude::*;

const PERIODS_NS: [u64; 4] = [MS / 4, MS / 2, 2 * MS, 8 * MS];

/// The wire: (when sent, x of the pose sent).
fn wire_x(link: &FakeLink) -> Vec<(u64, f64)> {
    link.wire
        .iter()
        .filter_map(|w| match *w {
            Wire::Sent { cmd, t_ns } => Some((t_ns, pose_of(&cmd.p).translation.vector.x)),
            _ => None,
        })
        .collect()
}

/// Every window of the wire: the largest excess over `max_speed × window`, mm.
fn worst_excess_mm(wire: &[(u64, f64)], speed_mm_s: f64) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    for (i, a) in wire.iter().enumerate() {
        for b in &wire[i + 1..] {
            let window_s = (b.0 - a.0) as f64 * 1e-9;
            worst = worst.max((b.1 - a.1).abs() - speed_mm_s * window_s);
        }
    }
    worst
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// A sender that always asks for the largest step the per-command rule allows (its
    /// jitter allowance included), sending every `period` with a jitter of up to half of it.
    #[test]
    fn no_send_rate_buys_speed_on_the_wire(
        period_index in 0usize..4,
        jitter in prop::collection::vec(0.0f64..0.5, 200),
        greed in 0.9f64..1.0,
    ) {
        let period = PERIODS_NS[period_index];
        let s = settings();
        let l = s.limits;
        let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
        let mut x = 0.0;
        let mut last_stamp = clock.now();
        let mut refused = 0;
        for (count, j) in jitter.iter().enumerate() {
            clock.advance(period + (period as f64 * j) as u64);
            let now = clock.now();
            let dt = (now - last_stamp + JITTER_ALLOWANCE_NS) as f64 * 1e-9;
            let ask = (l.max_speed_mm_s * dt).min(l.max_step_mm) * greed;
            let c = command(&at(x + ask, 0.0), count as u64 + 1, now);
            let before = link.wire.len();
            wake(&mut stage, &mut link, &clock, &[c], &mut out);
            if link.wire.len() > before {
                x += ask;
                last_stamp = now;
            } else {
                refused += 1;
            }
            out.clear();
        }
        let wire = wire_x(&link);
        let tolerance_mm = l.max_speed_mm_s * l.speed_tolerance_ns as f64 * 1e-9;
        let excess = worst_excess_mm(&wire, l.max_speed_mm_s);
        prop_assert!(
            excess <= tolerance_mm + 1e-6 * wire.len() as f64,
            "period {} ns: {excess} mm beyond max_speed × window (tolerance {tolerance_mm})",
            period
        );
        // The sustained speed on the wire, first send to last.
        let (a, b) = (wire[0], wire[wire.len() - 1]);
        let speed = (b.1 - a.1) / ((b.0 - a.0) as f64 * 1e-9);
        prop_assert!(
            speed <= l.max_speed_mm_s + tolerance_mm / ((b.0 - a.0) as f64 * 1e-9) + 1e-3,
            "{speed} mm/s"
        );
        // Asking for more than the limit is refused (faster than 50 mm/s on the clock).
        if period <= 2 * MS {
            prop_assert!(refused > 0);
        }
    }

    /// The gate's own limiter output: exactly `max_speed` on the gate's timeline (stamped
    /// every `period`), delivered `delay` later (0..max_command_age, varying per command, in
    /// order: a late one may arrive with the next in one batch). Never refused.
    #[test]
    fn the_gates_tracking_is_never_refused_however_its_sends_jitter(
        period_index in 0usize..4,
        delays in prop::collection::vec(0.0f64..1.0, 300),
    ) {
        let period = PERIODS_NS[period_index];
        let s = settings();
        let l = s.limits;
        let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
        let t0 = clock.now();
        // (stamp, arrival, command)
        let mut queue = Vec::new();
        let mut arrival = t0;
        let step = l.max_speed_mm_s * period as f64 * 1e-9;
        for (i, d) in delays.iter().enumerate() {
            let stamp = t0 + (i as u64 + 1) * period;
            // Delays spread so far that a batch's newest is more than one step (max_step)
            // from the last sent are refused by the per-command rule (a stall's accumulated
            // motion is never sent in one jump): spread below that, and below the age bound.
            let spread_ns = (l.max_step_mm / l.max_speed_mm_s * 1e9) as u64 - period - MS / 10;
            let delay = (d * spread_ns.min(l.max_age_ns - MS / 10) as f64) as u64;
            arrival = arrival.max(stamp + delay);
            let c = command(&at(step * (i + 1) as f64, 0.0), i as u64 + 1, stamp);
            queue.push((arrival, c));
        }
        let mut i = 0;
        let mut feedback = Vec::new();
        while i < queue.len() {
            let t = queue[i].0;
            let mut batch = Vec::new();
            while i < queue.len() && queue[i].0 == t {
                batch.push(queue[i].1);
                i += 1;
            }
            clock.advance(t - clock.now());
            let mut o = StageOutput::default();
            wake(&mut stage, &mut link, &clock, &batch, &mut o);
            feedback.extend(o.feedback);
        }
        out.clear();
        for fb in &feedback {
            prop_assert_eq!(fb.refusal, 0, "refused: {:?}", fb);
        }
        // The newest of every batch went out, the last one included.
        let last = pose_of(&link.sent().last().unwrap().p);
        prop_assert!(
            translation_distance_mm(&last, &at(step * queue.len() as f64, 0.0))
                < FLOAT_TOLERANCE_MM * 10.0
        );
    }
}

/// The attack of the issue: a sender at 0.5 ms asking for the old rule's allowance every
/// time (5× the limit). On the wire: at most the limit plus the fixed tolerance.
#[test]
fn a_feed_at_half_a_millisecond_stays_within_the_limit_on_the_wire() {
    let s = settings();
    let l = s.limits;
    let (mut stage, mut link, clock, mut out) = started(&p_at(0.0, 0.0));
    let mut x = 0.0;
    for count in 1..=2000u64 {
        clock.advance(MS / 2);
        let now = clock.now();
        // 50 mm/s × (0.5 + 2) ms: what the per-command rule alone let through.
        let c = command(&at(x + 0.125, 0.0), count, now);
        let before = link.wire.len();
        wake(&mut stage, &mut link, &clock, &[c], &mut out);
        if link.wire.len() > before {
            x += 0.125;
        }
        out.clear();
    }
    let wire = wire_x(&link);
    let (a, b) = (wire[0], wire[wire.len() - 1]);
    let seconds = (b.0 - a.0) as f64 * 1e-9;
    let speed = (b.1 - a.1) / seconds;
    let tolerance_mm = l.max_speed_mm_s * l.speed_tolerance_ns as f64 * 1e-9;
    // 1 s of feed: at most 50 mm + 1.25 mm.
    assert!(seconds > 0.9, "{seconds}");
    assert!(
        b.1 - a.1 <= l.max_speed_mm_s * seconds + tolerance_mm + 1e-6,
        "{speed} mm/s over {seconds} s"
    );
    assert!(
        speed > 0.9 * l.max_speed_mm_s,
        "{speed} mm/s: the bound is not a stop"
    );
    assert!(worst_excess_mm(&wire, l.max_speed_mm_s) <= tolerance_mm + 1e-6);
}
