//! The failures every process's run shares: its iceoryx2 node, its services, its WaitSet.
//! (A service's failure, [`OpenError`], is the contract's.)

use std::fmt::Debug;

/// Creating a node failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot create the iceoryx2 node `{name}`: {cause}")]
pub struct NodeError {
    /// The node's name.
    pub name: String,
    /// iceoryx2's reason.
    pub cause: String,
}

/// A WaitSet could not be created, could not attach a listener or an interval, or its wait
/// failed.
#[derive(Debug, thiserror::Error)]
#[error("the WaitSet failed: {what}: {cause}")]
pub struct WaitSetError {
    /// What was being done (`cannot attach the frame listener`, `waiting`, ...).
    pub what: String,
    /// iceoryx2's reason.
    pub cause: String,
}

impl WaitSetError {
    /// `what` failed for iceoryx2's reason `cause`.
    pub fn new(what: impl Into<String>, cause: impl Debug) -> Self {
        Self {
            what: what.into(),
            cause: format!("{cause:?}"),
        }
    }
}

/// Running a process on the pipeline's iceoryx2 services failed. A process with failures of
/// its own (a source, a socket, a file) wraps this in its own run error.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The iceoryx2 node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A service could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The WaitSet could not be created, attached or waited on.
    #[error(transparent)]
    WaitSet(#[from] WaitSetError),
}

/// Implements `From` each cause of [`IpcError`] for a process's own run error `$err`, whose
/// variant `$variant` wraps an [`IpcError`]: `?` on a node, a service or a WaitSet then works
/// in that process's run as it does on an [`IpcError`].
///
/// ```
/// #[derive(Debug, thiserror::Error)]
/// enum RunError {
///     #[error(transparent)]
///     Ipc(#[from] perch_common::IpcError),
///     #[error("the source failed")]
///     Source,
/// }
/// perch_common::wraps_ipc_error!(RunError::Ipc);
/// fn open() -> Result<(), RunError> {
///     Err(perch_common::WaitSetError::new("waiting", "interrupted"))?
/// }
/// assert!(matches!(open(), Err(RunError::Ipc(perch_common::IpcError::WaitSet(_)))));
/// ```
#[macro_export]
macro_rules! wraps_ipc_error {
    ($err:ident :: $variant:ident) => {
        impl ::core::convert::From<$crate::NodeError> for $err {
            fn from(e: $crate::NodeError) -> Self {
                $err::$variant($crate::IpcError::Node(e))
            }
        }
        impl ::core::convert::From<$crate::OpenError> for $err {
            fn from(e: $crate::OpenError) -> Self {
                $err::$variant($crate::IpcError::Open(e))
            }
        }
        impl ::core::convert::From<$crate::WaitSetError> for $err {
            fn from(e: $crate::WaitSetError) -> Self {
                $err::$variant($crate::IpcError::WaitSet(e))
            }
        }
    };
}

/// iceoryx2's service error, named here for [`wraps_ipc_error`].
pub use perch_ipc::OpenError;
