//! The newest sample of each bridged service, answered to a query on its key: what an
//! iceoryx2 subscriber that joins late gets from the service's history of 1. A laptop's
//! `perch status --remote` reads the current values at once instead of waiting up to a
//! second for the next stats and supervisor status.

use std::sync::Mutex;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::Wait;

/// The newest encoded sample of each topic (by its index in the bridge's list).
#[derive(Debug)]
pub struct Latest {
    slots: Mutex<Vec<Option<ZBytes>>>,
}

impl Latest {
    /// Room for `n` topics, none heard yet.
    pub fn new(n: usize) -> Self {
        Self {
            slots: Mutex::new(vec![None; n]),
        }
    }

    /// Keeps `bytes` as topic `i`'s newest.
    pub fn set(&self, i: usize, bytes: ZBytes) {
        let mut s = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(slot) = s.get_mut(i) {
            *slot = Some(bytes);
        }
    }

    /// Topic `i`'s newest, if any came yet.
    pub fn get(&self, i: usize) -> Option<ZBytes> {
        let s = self.slots.lock().unwrap_or_else(|p| p.into_inner());
        s.get(i).cloned().flatten()
    }
}

/// A queryable could not be declared.
#[derive(Debug, thiserror::Error)]
#[error("cannot declare the Zenoh queryable `{key}`: {cause}")]
pub struct DeclareError {
    /// Its key.
    pub key: String,
    /// Zenoh's reason.
    pub cause: String,
}

/// One queryable per topic key, each answering with its topic's newest sample (no reply
/// before the first); dropping them undeclares them.
pub fn serve(
    session: &zenoh::Session,
    keys: &[(String, Encoding)],
    latest: &std::sync::Arc<Latest>,
) -> Result<Vec<zenoh::query::Queryable<()>>, DeclareError> {
    let mut out = Vec::new();
    for (i, (key, encoding)) in keys.iter().enumerate() {
        let (l, k, e) = (latest.clone(), key.clone(), encoding.clone());
        let q = session
            .declare_queryable(key.clone())
            .callback(move |query| {
                if let Some(bytes) = l.get(i) {
                    if let Err(err) = query.reply(k.clone(), bytes).encoding(e.clone()).wait() {
                        tracing::debug!(key = %k, "cannot answer a query: {err}");
                    }
                }
            })
            .wait()
            .map_err(|e| DeclareError {
                key: key.clone(),
                cause: e.to_string(),
            })?;
        out.push(q);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_newest_of_each_topic() {
        let l = Latest::new(2);
        assert!(l.get(0).is_none());
        l.set(0, ZBytes::from(vec![1u8]));
        l.set(0, ZBytes::from(vec![2u8]));
        l.set(5, ZBytes::from(vec![9u8]));
        assert_eq!(l.get(0).map(|b| b.to_bytes().into_owned()), Some(vec![2u8]));
        assert!(l.get(1).is_none() && l.get(5).is_none());
    }
}
