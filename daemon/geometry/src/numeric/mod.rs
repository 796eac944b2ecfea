//! Dense numerics below everything that computes: the f32 kernels the served networks spend
//! their time in ([`kernels`]) and the f64 Cholesky solves of the linear models and the filter
//! ([`linalg`]), and the machine's floor for that arithmetic, measured ([`floor`]).

pub mod floor;
pub mod kernels;
pub mod linalg;
