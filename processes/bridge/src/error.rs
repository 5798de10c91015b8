//! Why the bridge stops.

use tilt3d_common::ipc::IpcError;

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    #[error("Zenoh {what} on {key:?}: {detail}")]
    Declare { what: &'static str, key: String, detail: String },
}
