//! Event-driven wake-ups: a stage sleeps on the listener of the input topic that paces it
//! and wakes when a sample is published, or after a timeout so that stale inputs (a dead
//! upstream stage sends nothing) are noticed. Nothing here busy-spins.

use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::listener::ListenerWaitError;

use crate::clock::{now_ns, sleep_until_ns};
use crate::ports::Svc;
use crate::signals::Shutdown;

/// How far past its timeout a wait may return, or how long one step may take, before it is
/// logged as a stall: the gate's hold time.
const STALL_MARGIN_NS: u64 = 5_000_000;

/// The step bound of [`event_loop`]: a step longer than this is logged as a stall.
pub const STEP_BOUND: Duration = Duration::from_nanos(STALL_MARGIN_NS);

/// Why the stage was woken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// 1 when the listener fired, 0 when the wait timed out or was interrupted.
    pub fired: u64,
    /// When the wake-up was handled (monotonic ns).
    pub now_ns: u64,
}

impl Wake {
    /// True when listener `index` fired.
    pub fn fired(&self, index: usize) -> bool {
        index < 64 && self.fired & (1 << index) != 0
    }

    /// True when nothing fired: the timeout elapsed.
    pub fn timed_out(&self) -> bool {
        self.fired == 0
    }
}

/// The event loop could not run, or the stage's step asked to stop with an error.
#[derive(Debug, thiserror::Error)]
pub enum LoopError<E> {
    /// Waiting failed.
    #[error("waiting for input failed: {0}")]
    Wait(String),
    /// The stage's step returned an error.
    #[error(transparent)]
    Step(E),
}

/// What the step wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep waiting (at most the loop's timeout).
    Continue,
    /// Keep waiting, but wake by this monotonic time (ns) even if nothing arrives, when that
    /// comes before the loop's timeout: a stage that knows when its next duty falls due (the
    /// gate's stale-input hold) meets it exactly instead of on the next timeout tick.
    ContinueUntil(u64),
    /// Leave the loop (for example: end of input).
    Stop,
}

/// Calls `step` once at once, then waits on `listener` with `timeout` (or until the deadline
/// of [`Flow::ContinueUntil`]) and calls `step` after every wake-up, until `shutdown` is
/// requested or `step` says [`Flow::Stop`] or fails.
///
/// A stage waits on exactly one listener: the event of the input that paces it (its other
/// inputs are read on each wake-up, see [`crate::ports::Ports::polled_subscriber`]), so no
/// WaitSet is needed and a wake-up is one `futex` call ([`crate::futex_event`]).
/// Notifications are consumed before `step` runs; `step` reads the samples from its
/// subscribers.
pub fn event_loop<E>(
    listener: &Listener<Svc>,
    timeout: Duration,
    shutdown: &Shutdown,
    step: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<(), LoopError<E>> {
    paced_loop(listener, timeout, STEP_BOUND, Pacing::Event, shutdown, step)
}

/// How a stage waits for the input that paces it (`[wake]` in the configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// Sleep until the input's notification: one futex call each way, no CPU while waiting.
    Event,
    /// Sleep until `lead_ns` before the next input is due (`period_ns` after the last
    /// arrival), poll the listener without system calls for at most `window_ns`, then fall
    /// back to the event wait. Costs up to `window_ns` of CPU per period.
    LowLatency {
        /// The input's nominal period.
        period_ns: u64,
        /// How early polling starts.
        lead_ns: u64,
        /// The longest poll per period.
        window_ns: u64,
    },
}

impl Pacing {
    /// The pacing for `[wake]` (times in µs): `low_latency` false is [`Pacing::Event`].
    pub fn new(low_latency: bool, period_us: u32, lead_us: u32, window_us: u32) -> Self {
        if low_latency {
            Pacing::LowLatency {
                period_ns: u64::from(period_us) * 1000,
                lead_ns: u64::from(lead_us) * 1000,
                window_ns: u64::from(window_us) * 1000,
            }
        } else {
            Pacing::Event
        }
    }
}

/// [`event_loop`] with a step bound (a step longer than `step_bound` is logged as a stall;
/// the slave link waits for the controller's cycle) and a choice of [`Pacing`].
pub fn paced_loop<E>(
    listener: &Listener<Svc>,
    timeout: Duration,
    step_bound: Duration,
    pacing: Pacing,
    shutdown: &Shutdown,
    mut step: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<(), LoopError<E>> {
    let step_bound_ns = step_bound.as_nanos() as u64;
    let timeout_ns = timeout.as_nanos() as u64;
    // The first step runs at once (as after a timeout): it drains what arrived before the
    // loop began and may set the first deadline.
    let mut wait_ns = 0;
    let mut last_arrival_ns: Option<u64> = None;
    while !shutdown.requested() {
        let waited_from = now_ns();
        let fired = wait(listener, waited_from, wait_ns, pacing, last_arrival_ns)?;
        let woke = now_ns();
        if fired != 0 {
            last_arrival_ns = Some(woke);
        }
        // A wake-up much later than asked is a stall: logged, so that a lag tail can be
        // traced to the host or to a stage.
        if woke - waited_from > wait_ns + STALL_MARGIN_NS {
            tracing::warn!(
                "stall: the wait for input returned after {:.2} ms (timeout {:.2} ms)",
                (woke - waited_from) as f64 * 1e-6,
                wait_ns as f64 * 1e-6
            );
        }
        match run_step(
            &mut step,
            Wake {
                fired,
                now_ns: woke,
            },
            step_bound_ns,
        )? {
            Some(flow) => wait_ns = next_wait(flow, timeout_ns),
            None => return Ok(()),
        }
    }
    Ok(())
}

/// One wait of at most `wait_ns` from `from_ns`: 1 when the listener fired, 0 when the time
/// ran out or a signal came (the loop steps, then checks its shutdown flag).
fn wait<E>(
    listener: &Listener<Svc>,
    from_ns: u64,
    wait_ns: u64,
    pacing: Pacing,
    last_arrival_ns: Option<u64>,
) -> Result<u64, LoopError<E>> {
    let mut fired = 0u64;
    let end_ns = from_ns + wait_ns;
    let timed = |fired: &mut u64, until_ns: u64| -> Result<(), LoopError<E>> {
        let left = until_ns.saturating_sub(now_ns());
        let result = if left == 0 {
            listener.try_wait(|_| *fired = 1)
        } else {
            listener.timed_wait(|_| *fired = 1, Duration::from_nanos(left))
        };
        match result {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(LoopError::Wait(format!("{e:?}"))),
        }
    };
    if let (
        Pacing::LowLatency {
            period_ns,
            lead_ns,
            window_ns,
        },
        Some(last),
    ) = (pacing, last_arrival_ns)
    {
        let poll_from = (last + period_ns).saturating_sub(lead_ns);
        let poll_until = (poll_from + window_ns).min(end_ns);
        if from_ns < poll_until {
            // Asleep until shortly before the input is due (an early input still wakes it).
            if from_ns < poll_from {
                timed(&mut fired, poll_from.min(end_ns))?;
            }
            // Then poll: reading the listener's shared state makes no system call, and a
            // notifier that finds nobody asleep makes none either.
            while fired == 0 && now_ns() < poll_until {
                if let Err(e) = listener.try_wait(|_| fired = 1)
                    && e != ListenerWaitError::InterruptSignal
                {
                    return Err(LoopError::Wait(format!("{e:?}")));
                }
                core::hint::spin_loop();
            }
        }
    }
    if fired == 0 {
        timed(&mut fired, end_ns)?;
    }
    Ok(fired)
}

/// Calls `step` every `period` (absolute deadlines on the monotonic clock, so a late step
/// does not shift the next) until `shutdown` is requested or `step` says [`Flow::Stop`] or
/// fails. For a process that is woken by no publisher: the recorder drains its deep
/// subscriber buffers on its own schedule, so the pipeline's publishers never wake it.
pub fn timer_loop<E>(
    period: Duration,
    shutdown: &Shutdown,
    mut step: impl FnMut(Wake) -> Result<Flow, E>,
) -> Result<(), LoopError<E>> {
    let period_ns = (period.as_nanos() as u64).max(1);
    let mut due = now_ns();
    while !shutdown.requested() {
        sleep_until_ns(due);
        let woke = now_ns();
        if woke > due + STALL_MARGIN_NS {
            tracing::warn!(
                "stall: the timer woke {:.2} ms late",
                (woke - due) as f64 * 1e-6
            );
        }
        if run_step(
            &mut step,
            Wake {
                fired: 0,
                now_ns: woke,
            },
            STALL_MARGIN_NS,
        )?
        .is_none()
        {
            return Ok(());
        }
        // After a long stall, resume from now instead of running the missed periods at once.
        due = (due + period_ns).max(now_ns().saturating_sub(period_ns));
    }
    Ok(())
}

/// Runs one step, logs it when it stalled; `None` when the loop is to stop.
fn run_step<E>(
    step: &mut impl FnMut(Wake) -> Result<Flow, E>,
    wake: Wake,
    bound_ns: u64,
) -> Result<Option<Flow>, LoopError<E>> {
    let flow = step(wake);
    let stepped = now_ns() - wake.now_ns;
    if stepped > bound_ns {
        tracing::warn!("stall: one step took {:.2} ms", stepped as f64 * 1e-6);
    }
    match flow {
        Ok(Flow::Stop) => Ok(None),
        Ok(f) => Ok(Some(f)),
        Err(e) => Err(LoopError::Step(e)),
    }
}

/// The next wait after a step: the loop's timeout, or the time left to an earlier deadline
/// (the futex wait has nanosecond resolution, so a deadline is met exactly).
fn next_wait(flow: Flow, timeout_ns: u64) -> u64 {
    match flow {
        Flow::ContinueUntil(deadline_ns) => deadline_ns.saturating_sub(now_ns()).min(timeout_ns),
        _ => timeout_ns,
    }
}
