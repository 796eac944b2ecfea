//! PLACEHOLDER until the IPC measurement lands (interface only).
use std::path::Path;

use hatn_types::PerceptionSnapshot;

pub struct IpcOptions<'a> {
    pub map: Option<&'a Path>,
    pub model: Option<&'a Path>,
    pub adapt: bool,
    pub rounds: usize,
    pub fill: &'a mut dyn FnMut(u64, &mut PerceptionSnapshot),
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct IpcReport {
    pub rounds: usize,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub compute_p50_us: f64,
    pub compute_p99_us: f64,
    pub overhead_p50_us: f64,
    pub overhead_p99_us: f64,
    pub raw_iceoryx2_p50_us: f64,
    pub raw_iceoryx2_p99_us: f64,
    pub daemon: String,
}

pub fn measure_ipc(_opts: IpcOptions<'_>) -> anyhow::Result<IpcReport> {
    anyhow::bail!("not yet")
}

pub fn serve_pong(_prefix: &str) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
