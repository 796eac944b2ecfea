//! End-to-end tests against the real `hatnd` and `hatn` processes, in one test binary: each
//! file here is a module (add new ones below), so the suite links iceoryx2 and the client
//! once instead of once per file. The tests share this process, where each file used to run
//! alone in its own: each uses a service prefix of its own ([`hatn_e2e::unique_prefix`]), runs
//! a child test by its full name ([`hatn_e2e::test_name`]), and one that judges time holds
//! [`hatn_e2e::timed`], one that keeps the CPUs busy [`hatn_e2e::heavy`], so that the two kinds
//! never run side by side.

mod bench;
mod bench_ipc;
mod faults;
mod map_identity;
mod observe;
mod parent_death;
mod python;
mod replay;
mod service;
mod soak;
mod speed;
mod systemd;
mod users;
