//! This machine's floor for dense f32 arithmetic, measured where it is reported (`hatn bench`):
//! the peak rate of fused multiply-adds one core sustains, and the rate [`super::kernels`]'s
//! product reaches on a given shape at its best. A VM's speed moves by up to 2x from one minute
//! to the next, so a tick's time means something only against a floor measured beside it.

use std::hint::black_box;
use std::time::{Duration, Instant};

use super::kernels::matmul_add;

/// Independent accumulators of the peak loop: more than an FMA's latency times the units
/// (4 cycles x 2 on current x86), so the units never wait on a result.
const CHAINS: usize = 12;

/// Best-of rates, GFLOP/s (a multiply-add counts two).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PeakRates {
    /// 256-bit FMA (AVX2 + FMA), what the kernels run; `None` where the CPU lacks it.
    pub avx2_fma: Option<f64>,
    /// 512-bit FMA (AVX-512F); `None` where the CPU lacks it.
    pub avx512_fma: Option<f64>,
    /// Scalar multiply-adds the compiler may vectorise, the portable build's ceiling.
    pub portable: f64,
}

impl PeakRates {
    /// The highest of the rates: the machine's peak per core.
    pub fn best(&self) -> f64 {
        [self.avx2_fma, self.avx512_fma, Some(self.portable)]
            .into_iter()
            .flatten()
            .fold(0.0, f64::max)
    }
}

/// The peak multiply-add rate of the calling thread's core: each variant runs for about
/// `budget / 3` in rounds, the fastest round counts (a round that a time slice of another
/// process interrupted is slower, never faster).
pub fn peak_rates(budget: Duration) -> PeakRates {
    let each = budget / 3;
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = super::kernels::wide().then(|| {
            // SAFETY: the CPU has AVX2 and FMA (checked by `wide`).
            best_rate(each, |n| unsafe { fma256(n) })
        });
        let avx512 = std::arch::is_x86_feature_detected!("avx512f").then(|| {
            // SAFETY: the CPU has AVX-512F, checked just above.
            best_rate(each, |n| unsafe { fma512(n) })
        });
        PeakRates {
            avx2_fma: avx2,
            avx512_fma: avx512,
            portable: best_rate(each, portable),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    PeakRates {
        avx2_fma: None,
        avx512_fma: None,
        portable: best_rate(each, portable),
    }
}

/// The best rate of `run(iterations)`, which returns the FLOPs it did, over rounds of about a
/// millisecond for `budget`.
fn best_rate(budget: Duration, mut run: impl FnMut(u64) -> u64) -> f64 {
    let mut iterations = 1024u64;
    // Grow a round to about a millisecond, so the clock's resolution does not count.
    loop {
        let t0 = Instant::now();
        black_box(run(iterations));
        if t0.elapsed() >= Duration::from_micros(500) || iterations >= 1 << 30 {
            break;
        }
        iterations *= 2;
    }
    let started = Instant::now();
    let mut best = 0.0f64;
    while started.elapsed() < budget || best == 0.0 {
        let t0 = Instant::now();
        let flops = black_box(run(iterations));
        let ns = t0.elapsed().as_nanos().max(1) as f64;
        best = best.max(flops as f64 / ns);
    }
    best
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma256(iterations: u64) -> u64 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(0.999_9), _mm256_set1_ps(1e-7));
    let mut acc = [_mm256_set1_ps(1.0); CHAINS];
    for _ in 0..iterations {
        for x in &mut acc {
            *x = _mm256_fmadd_ps(*x, a, b);
        }
    }
    let mut sum = _mm256_setzero_ps();
    for x in acc {
        sum = _mm256_add_ps(sum, x);
    }
    black_box(sum);
    iterations * (CHAINS * 8 * 2) as u64
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fma512(iterations: u64) -> u64 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm512_set1_ps(0.999_9), _mm512_set1_ps(1e-7));
    let mut acc = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iterations {
        for x in &mut acc {
            *x = _mm512_fmadd_ps(*x, a, b);
        }
    }
    let mut sum = _mm512_setzero_ps();
    for x in acc {
        sum = _mm512_add_ps(sum, x);
    }
    black_box(sum);
    iterations * (CHAINS * 16 * 2) as u64
}

fn portable(iterations: u64) -> u64 {
    let mut acc = [[1.0f32; 8]; CHAINS];
    for _ in 0..iterations {
        for chain in &mut acc {
            for x in chain.iter_mut() {
                *x = *x * 0.999_9 + 1e-7;
            }
        }
        black_box(&mut acc);
    }
    iterations * (CHAINS * 8 * 2) as u64
}

/// The rate of `matmul_add` on `rows x d_in` times `d_in x d_out` at its best, GFLOP/s, for
/// about `budget` (the operands stay in cache, as a layer's weights do between rows).
pub fn product_rate(rows: usize, d_in: usize, d_out: usize, budget: Duration) -> f64 {
    let x: Vec<f32> = (0..rows * d_in)
        .map(|i| 0.5 + (i % 7) as f32 * 0.1)
        .collect();
    let w: Vec<f32> = (0..d_in * d_out)
        .map(|i| 0.01 * ((i % 13) as f32 - 6.0))
        .collect();
    let mut y = vec![0.0f32; rows * d_out];
    let flops = (2 * rows * d_in * d_out) as u64;
    best_rate(budget, |n| {
        for _ in 0..n {
            matmul_add(black_box(&x), rows, d_in, black_box(&w), d_out, &mut y);
        }
        black_box(&mut y);
        n * flops
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_are_positive_and_the_best_is_one_of_them() {
        let r = peak_rates(Duration::from_millis(30));
        assert!(r.portable > 0.0);
        let best = r.best();
        assert!(best >= r.portable);
        assert!([r.avx2_fma, r.avx512_fma, Some(r.portable)].contains(&Some(best)));
        assert!(product_rate(4, 16, 24, Duration::from_millis(5)) > 0.0);
    }
}
