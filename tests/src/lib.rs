//! Helpers for the end-to-end tests: find (or build) the real `hatnd`, start it under a unique
//! service prefix, and always stop it again.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use hatn_client::{Client, ClientConfig};
use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot};

/// 10 Hz perception.
pub const TICK_NS: u64 = 100_000_000;

/// `target/<profile>` of the running test executable (`target/<profile>/deps/<test>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// Builds `hatnd` and `hatn` once per test process, so they are never older than the sources.
fn built_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = profile_dir();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args([
            "build", "--quiet", "-p", "hatnd", "--bin", "hatnd", "-p", "hatn", "--bin", "hatn",
        ]);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        // The test executable lives in <target>/<profile>/deps.
        if let Some(target) = dir.parent() {
            cmd.env("CARGO_TARGET_DIR", target);
        }
        let status = cmd
            .status()
            .expect("running cargo build for hatnd and hatn");
        assert!(status.success(), "building hatnd and hatn failed");
        dir
    })
}

fn binary(name: &str, env_override: &str) -> PathBuf {
    if let Some(p) = std::env::var_os(env_override) {
        return PathBuf::from(p);
    }
    let p = built_dir().join(name);
    assert!(p.exists(), "{name} not found at {}", p.display());
    p
}

/// The `hatnd` binary (`HATND` overrides it).
pub fn hatnd_path() -> PathBuf {
    binary("hatnd", "HATND")
}

/// The `hatn` binary (`HATN` overrides it).
pub fn hatn_path() -> PathBuf {
    binary("hatn", "HATN")
}

/// A service prefix no other test (or test run) uses.
pub fn unique_prefix(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "hatn-e2e-{test}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A running hatnd, killed (and reaped) on drop.
pub struct Daemon {
    pub child: Child,
    pub prefix: String,
}

impl Daemon {
    pub fn start(prefix: &str) -> Daemon {
        Self::start_with(prefix, &[])
    }

    pub fn start_with(prefix: &str, extra: &[&str]) -> Daemon {
        let child = Command::new(hatnd_path())
            .args(["--prefix", prefix, "--log", "warn"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("starting hatnd");
        Daemon {
            child,
            prefix: prefix.to_owned(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// kill -9, then reap.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Whether the process is still running.
    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGTERM, then wait up to `timeout` for a clean exit; returns its exit code.
    pub fn terminate(&mut self, timeout: Duration) -> Option<i32> {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(st)) = self.child.try_wait() {
                return st.code();
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.alive() {
            self.kill9();
        }
    }
}

/// Client settings for tests: generous time-outs for a loaded 2-core machine.
pub fn client_config(prefix: &str) -> ClientConfig {
    ClientConfig {
        timeout: Duration::from_secs(20),
        ..ClientConfig::new(prefix)
    }
}

pub fn connect(prefix: &str) -> Client {
    quiet_iceoryx();
    Client::connect(&client_config(prefix)).expect("connecting to hatnd")
}

/// iceoryx2's console log: problems only.
pub fn quiet_iceoryx() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

pub fn car(id: u32, x: f32, vx: f32) -> AgentState {
    AgentState {
        track_id: id,
        kind: 1,
        x,
        y: 3.0 * id as f32,
        vx,
        vy: 0.0,
        yaw: 0.0,
        length: 4.5,
        width: 1.8,
        ..Default::default()
    }
}

/// A heap snapshot of this layout (never on the stack in bulk).
pub fn snapshot(seq: u64, agents: &[AgentState]) -> Box<PerceptionSnapshot> {
    let mut s = Box::new(PerceptionSnapshot {
        layout_version: LAYOUT_VERSION,
        len: 0,
        seq,
        stamp_ns: seq * TICK_NS,
        agents: [AgentState::default(); MAX_AGENTS],
    });
    for a in agents {
        s.push(*a);
    }
    s
}

/// `n` cars moving along x at 10 m/s, at perception step `seq`.
pub fn traffic(seq: u64, n: u32) -> Box<PerceptionSnapshot> {
    let t = seq as f32 * 0.1;
    let agents: Vec<AgentState> = (0..n).map(|i| car(i, 10.0 * t, 10.0)).collect();
    snapshot(seq, &agents)
}

/// Publishes `snap` and waits for the frame answering it (generous time-out); returns whether
/// it arrived fresh.
pub fn round_trip(client: &mut Client, snap: &PerceptionSnapshot) -> Option<bool> {
    client.publish(snap).expect("publishing");
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Some(f) = client
            .wait_next(Duration::from_millis(200))
            .expect("waiting")
            && f.source_seq == snap.seq
        {
            return Some(f.is_fresh());
        }
    }
    None
}

/// Two busy processes beside the test, as a loaded vehicle computer has; killed on drop.
/// The hangs these tests guard against show under load.
pub struct Busy {
    children: Vec<Child>,
}

impl Busy {
    pub fn start(n: usize) -> Busy {
        let children = (0..n)
            .map(|_| {
                Command::new("sh")
                    .args(["-c", "while :; do :; done"])
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .spawn()
                    .expect("starting a busy process")
            })
            .collect();
        Busy { children }
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A perception writer on iceoryx2 alone that publishes without notifying the daemon's event
/// service, as writers in other languages (or careless ones) do.
pub struct SilentWriter {
    publisher: iceoryx2::port::publisher::Publisher<
        iceoryx2::prelude::ipc::Service,
        PerceptionSnapshot,
        (),
    >,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl SilentWriter {
    /// Opens `prefix/perception` (the daemon must have created it).
    pub fn open(prefix: &str) -> SilentWriter {
        use iceoryx2::prelude::*;
        quiet_iceoryx();
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("creating a node");
        let name = hatn_types::ServiceNames::new(prefix).full(hatn_types::service::PERCEPTION);
        let service = node
            .service_builder(&ServiceName::new(&name).expect("service name"))
            .publish_subscribe::<PerceptionSnapshot>()
            .open()
            .expect("opening the perception service");
        let publisher = service
            .publisher_builder()
            .create()
            .expect("creating a publisher");
        SilentWriter {
            publisher,
            _node: node,
        }
    }

    pub fn publish(&self, snap: &PerceptionSnapshot) {
        let mut sample = self.publisher.loan_uninit().expect("loaning a snapshot");
        // SAFETY: a PerceptionSnapshot is plain old data, copied whole into the loaned chunk
        // (in place, never through the stack), after which it is initialised.
        let sample = unsafe {
            std::ptr::copy_nonoverlapping(snap, sample.payload_mut().as_mut_ptr(), 1);
            sample.assume_init()
        };
        // No notification: the daemon must find it by polling.
        sample.send().expect("publishing a snapshot");
    }
}

/// A copy of `frame` on the heap.
pub fn frame_copy(frame: &hatn_types::PredictionFrame) -> Box<hatn_types::PredictionFrame> {
    // SAFETY: PredictionFrame is plain old data (all-zero is valid); copied to the heap.
    let mut b: Box<hatn_types::PredictionFrame> = unsafe { Box::new_zeroed().assume_init() };
    unsafe { std::ptr::copy_nonoverlapping(frame, &mut *b, 1) };
    b
}

/// Waits for the frame answering snapshot `seq`; a copy of it and whether it was fresh.
pub fn answer_to(
    client: &mut Client,
    seq: u64,
    timeout: Duration,
) -> Option<(Box<hatn_types::PredictionFrame>, bool)> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(f) = client
            .wait_next(Duration::from_millis(100))
            .expect("waiting for a frame")
            && f.source_seq == seq
        {
            return Some((frame_copy(f.frame()), f.is_fresh()));
        }
    }
    None
}
