//! Who may use a deployment's shared memory.
//!
//! iceoryx2 0.10 creates every file of its own (the root directory, `/tmp/iceoryx2` by default,
//! its `nodes` and `services` directories, the service and node files, the shared-memory
//! segments under `/dev/shm`) readable and writable by their owner only, whatever the umask:
//! a process of another user can neither create a node there nor open a service. So every
//! iceoryx2 process of one deployment (hatnd, its planners, perception, the tools) runs under
//! one user, the owner of iceoryx2's root directory. [`check`] tells a process of another user
//! that before iceoryx2 fails with an error that does not say why (`InternalError`).
//!
//! iceoryx2's `dev_permissions` build feature makes everything readable and writable by every
//! local user; a root directory open to all (world-writable) passes [`check`].

use std::ffi::CStr;
use std::fmt;
use std::os::unix::fs::MetadataExt;

/// This process runs as another user than the one owning iceoryx2's files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OtherOwner {
    /// iceoryx2's root directory.
    pub root: String,
    pub owner_uid: u32,
    pub owner: Option<String>,
    pub uid: u32,
    pub user: Option<String>,
}

fn named(name: &Option<String>, uid: u32) -> String {
    match name {
        Some(n) => format!("'{n}' (uid {uid})"),
        None => format!("uid {uid}"),
    }
}

impl fmt::Display for OtherOwner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let owner = self
            .owner
            .clone()
            .unwrap_or_else(|| self.owner_uid.to_string());
        write!(
            f,
            "iceoryx2's shared memory ({}) belongs to user {} and this process runs as {}: \
             iceoryx2 0.10 lets only its owner use it, so run hatnd and every planner, \
             perception and tool process of this deployment as '{owner}' (or, when none runs, \
             remove {} and start them all as one user)",
            self.root,
            named(&self.owner, self.owner_uid),
            named(&self.user, self.uid),
            self.root,
        )
    }
}

impl std::error::Error for OtherOwner {}

/// iceoryx2's root directory as configured for this process.
pub fn iceoryx2_root() -> String {
    iceoryx2::config::Config::global_config()
        .global
        .root_path()
        .to_string()
}

/// `Err` when iceoryx2's root directory exists, belongs to another user and is not open to
/// all, and this process is not root (whom file permissions do not stop). A root directory
/// not created yet is this process's to create.
pub fn check() -> Result<(), OtherOwner> {
    check_root(&iceoryx2_root())
}

/// [`check`] for the root directory `root`.
pub fn check_root(root: &str) -> Result<(), OtherOwner> {
    let Ok(meta) = std::fs::metadata(root.trim_end_matches('/')) else {
        return Ok(());
    };
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let open_to_all = meta.mode() & 0o002 != 0;
    if uid == 0 || meta.uid() == uid || open_to_all {
        return Ok(());
    }
    Err(OtherOwner {
        root: root.to_owned(),
        owner_uid: meta.uid(),
        owner: user_name(meta.uid()),
        uid,
        user: user_name(uid),
    })
}

/// The login name of `uid`, if the user database has one.
pub fn user_name(uid: u32) -> Option<String> {
    let mut buf = vec![0u8; 4096];
    // SAFETY: all-zero bytes are a valid passwd (integers and null pointers).
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut found: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call and buf's length is passed; getpwuid_r
    // writes the strings pwd points to into buf.
    let rc = unsafe {
        libc::getpwuid_r(
            uid,
            &mut pwd,
            buf.as_mut_ptr().cast(),
            buf.len(),
            &mut found,
        )
    };
    if rc != 0 || found.is_null() || pwd.pw_name.is_null() {
        return None;
    }
    // SAFETY: on success pw_name points to a NUL-terminated string inside buf, alive here.
    let name = unsafe { CStr::from_ptr(pwd.pw_name) };
    Some(name.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_or_own_root_is_usable() {
        assert!(check_root("/nonexistent/hatn-access-test/").is_ok());
        let dir = std::env::temp_dir().join(format!("hatn-access-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        assert!(check_root(&dir.display().to_string()).is_ok());
        let _ = std::fs::remove_dir(&dir);
    }

    #[test]
    fn the_refusal_is_one_line_naming_the_owner() {
        let e = OtherOwner {
            root: "/tmp/iceoryx2/".into(),
            owner_uid: 990,
            owner: Some("hatn".into()),
            uid: 1001,
            user: None,
        };
        let line = e.to_string();
        assert!(!line.contains('\n'));
        assert!(
            line.contains("'hatn' (uid 990)") && line.contains("uid 1001"),
            "{line}"
        );
        assert!(line.contains("as 'hatn'"), "{line}");
    }

    #[test]
    fn root_has_a_name() {
        assert_eq!(user_name(0).as_deref(), Some("root"));
    }
}
