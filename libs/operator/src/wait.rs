//! Waiting for a sample, with a deadline.

use perch_common::{now_ns, Inlet};
use std::fmt::Debug;
use std::time::Duration;

/// How long a request waits for each process's acknowledgement of it.
pub const ACK_WAIT: Duration = Duration::from_secs(2);

/// Waits up to `timeout` for a sample (history gives the last one at once when it exists).
pub fn wait_latest<T: Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static>(
    inlet: &mut Inlet<T>,
    timeout: Duration,
) -> Option<T> {
    let until = now_ns() + timeout.as_nanos() as u64;
    loop {
        if let Some(v) = inlet.latest() {
            return Some(v);
        }
        let now = now_ns();
        if now >= until {
            return None;
        }
        inlet.wait_event(Duration::from_nanos((until - now).min(50_000_000)));
    }
}

/// The first sample of `inlet` (the buffered ones, then those that come) for which `pick`
/// says something, within `timeout`.
pub fn wait_for<T: Debug + Copy + iceoryx2::prelude::ZeroCopySend + 'static, R>(
    inlet: &mut Inlet<T>,
    timeout: Duration,
    mut pick: impl FnMut(&T) -> Option<R>,
) -> Option<(T, R)> {
    let until = now_ns() + timeout.as_nanos() as u64;
    loop {
        while let Some(v) = inlet.next() {
            if let Some(r) = pick(&v) {
                return Some((v, r));
            }
        }
        let now = now_ns();
        if now >= until {
            return None;
        }
        inlet.wait_event(Duration::from_nanos((until - now).min(50_000_000)));
    }
}
