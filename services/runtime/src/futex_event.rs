//! A futex doorbell as the trigger of iceoryx2's events: one `futex` call to sleep, one to
//! wake, none when nobody sleeps.
//!
//! iceoryx2 0.10's default ipc event is a unix datagram socket beside a counting bit set in
//! shared memory. A timed wait on it costs about seven system calls (two `fcntl` to make the
//! socket blocking, `setsockopt` for the timeout, `recvfrom`, two `fcntl` back, a `recvfrom`
//! that ends in EAGAIN), the notifier one `sendto`. iceoryx2's semaphore trigger needs no
//! socket, but its timed wait on the monotonic clock is an adaptive loop (10 000
//! `sched_yield`s, then 100 µs and 10 ms sleeps): a whole core while waiting, and up to 10 ms
//! late. So dynreg plugs its own trigger into iceoryx2's event framework
//! (`iceoryx2_cal::event::common::EventImpl`, whose bit set, notification state and storage
//! it keeps): the shared state is two counters, and a waiter sleeps in `FUTEX_WAIT` on the
//! first with a relative timeout, which the kernel measures on `CLOCK_MONOTONIC` at
//! nanosecond resolution (the WaitSet's timeout had whole milliseconds).
//!
//! Protocol: a notifier adds one to `rung`, then wakes the waiter only if `sleepers` says
//! one sleeps. A waiter counts itself into `sleepers`, reads `rung` again and sleeps only
//! while it still equals the last value it consumed; the kernel re-checks that value before
//! sleeping. Both sides use sequentially consistent operations, so at least one of them sees
//! the other: a ring is never slept through.

use core::fmt::Debug;
use core::marker::PhantomData;
use core::mem::MaybeUninit;
use core::ptr::NonNull;
use core::sync::atomic::{AtomicU32, Ordering};
use core::time::Duration;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet;
use iceoryx2_bb_system_types::file_name::FileName;
use iceoryx2_bb_system_types::path::Path;
use iceoryx2_cal::dynamic_storage::{DynamicStorage, posix_shared_memory};
use iceoryx2_cal::event::common::EventImpl;
use iceoryx2_cal::event::event_state::EventState;
use iceoryx2_cal::event::trigger::{Configuration, HandlerInterface, State, WaiterInterface};
use iceoryx2_cal::event::{
    ListenerCreateError, ListenerWaitError, NotifierNotifyError, NotifierOpenError,
};
use iceoryx2_cal::named_concept::{NamedConceptPathHintRemoveError, NamedConceptRemoveError};

/// The doorbell in the event's shared memory.
#[derive(Debug)]
#[repr(C)]
pub struct FutexMgmt {
    /// Incremented by every ring; the futex word.
    rung: AtomicU32,
    /// How many waiters are in (or about to enter) `FUTEX_WAIT`.
    sleepers: AtomicU32,
}

// SAFETY: two plain integers at fixed offsets, no pointers: valid in every process mapping.
unsafe impl ZeroCopySend for FutexMgmt {}

/// The event type dynreg's services use (see [`crate::service_type::DynregIpc`]).
pub type FutexEvent = EventImpl<
    RelocatableCountingBitSet,
    FutexMgmt,
    FutexStorage,
    FutexHandle<RelocatableCountingBitSet, FutexStorage>,
    FutexWaiter<RelocatableCountingBitSet, FutexStorage>,
>;

/// Where the event state and the doorbell live: POSIX shared memory, as for iceoryx2's own.
pub type FutexStorage = posix_shared_memory::Storage<State<RelocatableCountingBitSet, FutexMgmt>>;

fn futex_wake(word: &AtomicU32) {
    // SAFETY: `word` is a live, aligned u32 in a shared mapping; FUTEX_WAKE only reads its
    // address. Not FUTEX_PRIVATE: the waiter is in another process.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            i32::MAX,
            core::ptr::null::<libc::timespec>(),
        );
    }
}

/// Sleeps while `*word == expected`, at most `timeout`. Returns the errno (0 when woken).
fn futex_wait(word: &AtomicU32, expected: u32, timeout: Duration) -> i32 {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: as in `futex_wake`; `ts` outlives the call. FUTEX_WAIT's timeout is relative
    // and measured on CLOCK_MONOTONIC.
    let r = unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT,
            expected,
            &ts as *const libc::timespec,
        )
    };
    if r == 0 {
        0
    } else {
        std::io::Error::last_os_error().raw_os_error().unwrap_or(0)
    }
}

/// A notifier's side: rings the doorbell.
#[derive(Debug)]
pub struct FutexHandle<E, S> {
    mgmt: NonNull<FutexMgmt>,
    _marker: PhantomData<(E, S)>,
}

// SAFETY: the pointer targets atomics in shared memory that the owning `EventImpl` handle
// keeps mapped for this value's whole life.
unsafe impl<E, S> Send for FutexHandle<E, S> {}
// SAFETY: as above; every access is atomic.
unsafe impl<E, S> Sync for FutexHandle<E, S> {}

impl<E, S> Abandonable for FutexHandle<E, S> {
    unsafe fn abandon_in_place(_this: NonNull<Self>) {}
}

impl<E: EventState, S: DynamicStorage<State<E, FutexMgmt>>> HandlerInterface<E, FutexMgmt, S>
    for FutexHandle<E, S>
{
    fn open(
        _name: &FileName,
        _config: &Configuration,
        mgmt: &FutexMgmt,
    ) -> Result<Self, NotifierOpenError> {
        Ok(Self {
            mgmt: NonNull::from(mgmt),
            _marker: PhantomData,
        })
    }

    fn notify(&self) -> Result<(), NotifierNotifyError> {
        // SAFETY: see the type's Send/Sync note.
        let mgmt = unsafe { self.mgmt.as_ref() };
        mgmt.rung.fetch_add(1, Ordering::SeqCst);
        if mgmt.sleepers.load(Ordering::SeqCst) > 0 {
            futex_wake(&mgmt.rung);
        }
        Ok(())
    }
}

/// The listener's side: sleeps on the doorbell.
#[derive(Debug)]
pub struct FutexWaiter<E, S> {
    mgmt: NonNull<FutexMgmt>,
    /// The last `rung` value consumed.
    seen: AtomicU32,
    _marker: PhantomData<(E, S)>,
}

// SAFETY: as for `FutexHandle`: the owning `EventImpl` listener keeps the mapping alive.
unsafe impl<E, S> Send for FutexWaiter<E, S> {}
// SAFETY: as above; every access is atomic.
unsafe impl<E, S> Sync for FutexWaiter<E, S> {}

impl<E, S> Abandonable for FutexWaiter<E, S> {
    unsafe fn abandon_in_place(_this: NonNull<Self>) {}
}

impl<E, S> FutexWaiter<E, S> {
    fn mgmt(&self) -> &FutexMgmt {
        // SAFETY: see the type's Send/Sync note.
        unsafe { self.mgmt.as_ref() }
    }

    /// Consumes a ring if there is one.
    fn take(&self) -> bool {
        let rung = self.mgmt().rung.load(Ordering::SeqCst);
        let seen = self.seen.load(Ordering::Relaxed);
        if rung != seen {
            self.seen.store(rung, Ordering::Relaxed);
            true
        } else {
            false
        }
    }

    /// Waits for a ring until `deadline` (monotonic), or for ever when `None`.
    fn wait_until(&self, deadline: Option<std::time::Instant>) -> Result<(), ListenerWaitError> {
        loop {
            if self.take() {
                return Ok(());
            }
            let left = match deadline {
                Some(d) => {
                    let left = d.saturating_duration_since(std::time::Instant::now());
                    if left.is_zero() {
                        return Ok(());
                    }
                    left
                }
                // A bounded sleep even when asked to block: the loop re-checks.
                None => Duration::from_secs(3600),
            };
            let mgmt = self.mgmt();
            let seen = self.seen.load(Ordering::Relaxed);
            mgmt.sleepers.fetch_add(1, Ordering::SeqCst);
            let errno = if mgmt.rung.load(Ordering::SeqCst) == seen {
                futex_wait(&mgmt.rung, seen, left)
            } else {
                0
            };
            mgmt.sleepers.fetch_sub(1, Ordering::SeqCst);
            match errno {
                // Woken, the word changed before sleeping, timed out, or spurious: re-check.
                0 | libc::EAGAIN | libc::ETIMEDOUT => {}
                // A signal: the caller decides (a stage checks its shutdown flag).
                libc::EINTR => return Err(ListenerWaitError::InterruptSignal),
                _ => return Err(ListenerWaitError::InternalFailure),
            }
        }
    }
}

impl<E: EventState, S: DynamicStorage<State<E, FutexMgmt>>> WaiterInterface<E, FutexMgmt, S>
    for FutexWaiter<E, S>
{
    const IS_FILE_DESCRIPTOR_BASED: bool = false;

    unsafe fn remove(
        _name: &FileName,
        _config: &Configuration,
    ) -> Result<bool, NamedConceptRemoveError> {
        // Nothing outside the event's storage, which iceoryx2 removes itself.
        Ok(true)
    }

    fn remove_path_hint(_value: &Path) -> Result<(), NamedConceptPathHintRemoveError> {
        Ok(())
    }

    fn create(
        _name: &FileName,
        _config: &Configuration,
        mgmt: &mut MaybeUninit<FutexMgmt>,
    ) -> Result<Self, ListenerCreateError> {
        let mgmt = mgmt.write(FutexMgmt {
            rung: AtomicU32::new(0),
            sleepers: AtomicU32::new(0),
        });
        Ok(Self {
            mgmt: NonNull::from(&*mgmt),
            seen: AtomicU32::new(0),
            _marker: PhantomData,
        })
    }

    fn try_wait(&self) -> Result<(), ListenerWaitError> {
        self.take();
        Ok(())
    }

    fn timed_wait(&self, timeout: Duration) -> Result<(), ListenerWaitError> {
        self.wait_until(Some(std::time::Instant::now() + timeout))
    }

    fn blocking_wait(&self) -> Result<(), ListenerWaitError> {
        self.wait_until(None)
    }

    fn empty_buffer(&self) -> Result<(), ListenerWaitError> {
        self.take();
        Ok(())
    }
}
