//! Errors of the client, one line each.

use std::fmt;
use std::time::Duration;

/// Why a [`Client`](crate::Client) call failed. Each variant displays as one line a user can act on.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(
        "no hatnd answered on prefix '{prefix}' within {waited:?} (is hatnd running with --prefix {prefix}?)"
    )]
    Timeout { prefix: String, waited: Duration },
    #[error(
        "hatnd on prefix '{prefix}' uses another wire layout than this client (layout v{ours}, service '{service}'): rebuild the client and the daemon from the same hatn-types"
    )]
    IncompatibleLayout {
        prefix: String,
        service: String,
        ours: u32,
    },
    #[error("invalid service prefix '{0}' (use letters, digits, '-', '_' and '/')")]
    InvalidPrefix(String),
    #[error(
        "service '{service}' of prefix '{prefix}' exists but is {state} (a process died while creating it?): remove its files under iceoryx2's root (/tmp/iceoryx2 by default) and start hatnd again, or use another prefix"
    )]
    BrokenService {
        prefix: String,
        service: String,
        state: &'static str,
    },
    /// iceoryx2's files belong to another user, whom iceoryx2 0.10 alone lets use them.
    #[error("{0}")]
    OtherUser(#[from] hatn_types::access::OtherOwner),
    /// The caller holds more shared frames than the daemon lets a client borrow.
    #[error(
        "too many frames held: hatnd lets a client borrow 2 frames; drop frames older than the newest (and the views taken from them)"
    )]
    TooManyFrames,
    #[error("iceoryx2: {what} failed: {detail}")]
    Ipc { what: String, detail: String },
}

impl ClientError {
    /// Whether waiting cannot mend it: a daemon of another layout, a bad prefix, or
    /// shared memory of another user.
    pub fn is_lasting(&self) -> bool {
        matches!(
            self,
            ClientError::IncompatibleLayout { .. }
                | ClientError::InvalidPrefix(_)
                | ClientError::OtherUser(_)
        )
    }

    pub(crate) fn ipc(what: impl Into<String>, detail: impl fmt::Debug) -> Self {
        Self::Ipc {
            what: what.into(),
            detail: hatn_types::words(&detail),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// iceoryx2's errors read as words, not as their Debug names.
    #[test]
    fn ipc_errors_are_one_line_of_words() {
        let e = ClientError::ipc(
            "creating the node",
            iceoryx2::node::NodeCreationFailure::InternalError,
        );
        assert_eq!(
            e.to_string(),
            "iceoryx2: creating the node failed: internal error"
        );
    }
}
