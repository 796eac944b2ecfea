//! The few numeric kernels the served networks spend their time in: a dense product, a dot
//! product and the gate activations. Activations use a branch-free exponential (Cephes' `expf`
//! polynomial, about 1e-7 relative error), so loops over them vectorise, which libm's `tanhf`
//! and `expf` do not. On x86-64 with AVX2 and FMA (checked once at run time) the same
//! loops are compiled for those instructions, with the multiply-adds of the products, the dot
//! products and the vector activations' polynomials fused (so their last bits differ from the
//! portable build's; both are within 1e-5 of the definition). Where the CPU also has AVX-512F,
//! the products and the GRU's gates run on 512-bit vectors: every output is accumulated in the
//! same order with the same fused operations as in the AVX2 build, so the two give the same
//! bits, twice as fast on a core with full-width 512-bit FMA units.

/// `e^x`, branch-free; inputs are clamped to the range where `f32` neither overflows nor goes
/// subnormal.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    exp_with::<Separate>(x)
}

/// [`exp`] with its polynomial's multiply-adds as `M` does them (fused in the AVX2 builds).
#[inline(always)]
fn exp_with<M: MulAdd>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 * 2^23: adding and subtracting it rounds to the nearest integer without a branch.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = M::mul_add(x, LOG2E, ROUND);
    let n = shifted - ROUND;
    // n as an integer, read from the low mantissa bits of `shifted` (an `as i32` cast
    // saturates and checks for NaN lane by lane, which stops the loops from vectorising).
    let n_int = shifted.to_bits() as i32 - ROUND.to_bits() as i32;
    let r = M::mul_add(-n, LN2_LO, M::mul_add(-n, LN2_HI, x));
    let mut p = 1.987_569_1e-4_f32;
    p = M::mul_add(p, r, 1.398_199_9e-3);
    p = M::mul_add(p, r, 8.333_452e-3);
    p = M::mul_add(p, r, 4.166_579_6e-2);
    p = M::mul_add(p, r, 1.666_666_5e-1);
    p = M::mul_add(p, r, 0.5);
    let e = M::mul_add(p * r, r, r) + 1.0;
    e * f32::from_bits(((n_int + 127) << 23) as u32)
}

#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x = 1 - 2 / (e^{2x} + 1)`: absolute error about 1e-7 (what the networks need).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    tanh_with::<Separate>(x)
}

#[inline(always)]
fn tanh_with<M: MulAdd>(x: f32) -> f32 {
    let x = x.clamp(-9.0, 9.0);
    1.0 - 2.0 / (exp_with::<M>(2.0 * x) + 1.0)
}

/// Gate inputs are clamped to this before their sigmoid, so that the product of two of its
/// denominators stays finite (one division serves both gates); σ(−20) is 2e-9.
const GATE_CLAMP: f32 = 20.0;

/// Whether this CPU runs the AVX2 builds (std caches the detection).
#[cfg(target_arch = "x86_64")]
pub fn wide() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

/// Whether this CPU also runs the AVX-512 builds.
#[cfg(target_arch = "x86_64")]
pub fn widest() -> bool {
    wide() && std::arch::is_x86_feature_detected!("avx512f")
}

/// `tanh` of every element.
pub fn tanh_in_place(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if widest() {
        // SAFETY: the CPU has AVX-512F, AVX2 and FMA, checked just above.
        unsafe { tanh_widest(v) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the CPU has AVX2 and FMA, checked just above.
        unsafe { tanh_wide(v) };
        return;
    }
    tanh_body::<Separate>(v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn tanh_wide(v: &mut [f32]) {
    tanh_body::<Fused>(v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn tanh_widest(v: &mut [f32]) {
    tanh_body::<Fused>(v)
}

#[inline(always)]
fn tanh_body<M: MulAdd>(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = tanh_with::<M>(*x));
}

/// `y[r] += x[r] W` for `rows` rows, `W` row-major `[d_in, d_out]` (burn's layout).
pub fn matmul_add(x: &[f32], rows: usize, d_in: usize, w: &[f32], d_out: usize, y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if widest() {
        // SAFETY: the CPU has AVX-512F, AVX2 and FMA, checked just above.
        unsafe { matmul_widest(x, rows, d_in, w, d_out, y) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the CPU has AVX2 and FMA, checked just above.
        unsafe { matmul_wide(x, rows, d_in, w, d_out, y) };
        return;
    }
    matmul_body::<Separate>(x, rows, d_in, w, d_out, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn matmul_wide(x: &[f32], rows: usize, d_in: usize, w: &[f32], d_out: usize, y: &mut [f32]) {
    matmul_body::<Fused>(x, rows, d_in, w, d_out, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn matmul_widest(x: &[f32], rows: usize, d_in: usize, w: &[f32], d_out: usize, y: &mut [f32]) {
    // Sixteen 16-lane accumulators per group of four rows (of the 32 registers), eight per
    // pair: enough independent sums for two FMA units; one weight load serves four rows.
    let mut r = 0;
    while r + 4 <= rows {
        row_group::<Fused, 4, 64, 32, 16>(x, r, d_in, w, d_out, y);
        r += 4;
    }
    if rows - r == 3 {
        row_group::<Fused, 3, 64, 32, 16>(x, r, d_in, w, d_out, y);
        r += 3;
    }
    while r + 2 <= rows {
        row_group::<Fused, 2, 64, 32, 16>(x, r, d_in, w, d_out, y);
        r += 2;
    }
    single_rows::<Fused, true>(x, r, rows, d_in, w, d_out, y);
}

/// `Σ a_i b_i` with eight partial sums (a single running sum waits on each add and never
/// vectorises): the Jacobian's and the attention's dot products.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the CPU has AVX2 and FMA, checked just above.
        return unsafe { dot_wide(a, b) };
    }
    dot_body::<Separate>(a, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn dot_wide(a: &[f32], b: &[f32]) -> f32 {
    dot_body::<Fused>(a, b)
}

#[inline(always)]
fn dot_body<M: MulAdd>(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            acc[k] = M::mul_add(x[k], y[k], acc[k]);
        }
    }
    let mut sum = acc.iter().sum::<f32>();
    for i in n / 8 * 8..n {
        sum = M::mul_add(a[i], b[i], sum);
    }
    sum
}

/// `a b + c`: fused where the CPU has FMA (one instruction, one rounding), else a multiply
/// and an add (`f32::mul_add` without the instruction is a slow library call). Rust never
/// fuses `acc += a * b` on its own.
trait MulAdd {
    fn mul_add(a: f32, b: f32, c: f32) -> f32;
}

struct Fused;
struct Separate;

impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

impl MulAdd for Separate {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

#[inline(always)]
fn matmul_body<M: MulAdd>(
    x: &[f32],
    rows: usize,
    d_in: usize,
    w: &[f32],
    d_out: usize,
    y: &mut [f32],
) {
    // Rows in pairs that share each load of W (the SGN runs a row per node and step, the EDN
    // a row per mode), 32 columns at a time: eight accumulators, enough independent sums to
    // hide the FMA latency, and two broadcasts and four loads of W per eight multiply-adds
    // (faster on this project's shapes than groups of four rows; see benches). An odd row count
    // starts with a group of three (24 columns) where the columns are a multiple of 24 (about
    // as fast as a pair there), else ends with a single row.
    let mut r = 0;
    if !rows.is_multiple_of(2) && rows >= 3 && d_out.is_multiple_of(24) {
        row_group::<M, 3, 24, 8, 8>(x, r, d_in, w, d_out, y);
        r = 3;
    }
    while r + 2 <= rows {
        row_group::<M, 2, 32, 8, 8>(x, r, d_in, w, d_out, y);
        r += 2;
    }
    if r < rows {
        single_rows::<M, false>(x, r, rows, d_in, w, d_out, y);
    }
}

/// Rows `r .. r + R` of the product, `B` columns at a time, then `B2`, `B3`, then 8 (each
/// output accumulated over the inputs in order, whatever the block: the same bits in any
/// grouping).
#[inline(always)]
fn row_group<M: MulAdd, const R: usize, const B: usize, const B2: usize, const B3: usize>(
    x: &[f32],
    r: usize,
    d_in: usize,
    w: &[f32],
    d_out: usize,
    y: &mut [f32],
) {
    let xs = &x[r * d_in..(r + R) * d_in];
    let ys = &mut y[r * d_out..(r + R) * d_out];
    let mut o = 0;
    while o + B <= d_out {
        block_rows::<M, R, B>(xs, d_in, w, d_out, o, ys);
        o += B;
    }
    while B2 > 8 && o + B2 <= d_out {
        block_rows::<M, R, B2>(xs, d_in, w, d_out, o, ys);
        o += B2;
    }
    while B3 > 8 && o + B3 <= d_out {
        block_rows::<M, R, B3>(xs, d_in, w, d_out, o, ys);
        o += B3;
    }
    while o + 8 <= d_out {
        block_rows::<M, R, 8>(xs, d_in, w, d_out, o, ys);
        o += 8;
    }
    for o in o..d_out {
        for q in 0..R {
            ys[q * d_out + o] += column_dot::<M>(&xs[q * d_in..(q + 1) * d_in], w, d_out, o);
        }
    }
}

/// Rows `from .. rows`, one at a time; `WIDEST`: with the 512-bit build's wider blocks.
#[inline(always)]
fn single_rows<M: MulAdd, const WIDEST: bool>(
    x: &[f32],
    from: usize,
    rows: usize,
    d_in: usize,
    w: &[f32],
    d_out: usize,
    y: &mut [f32],
) {
    for r in from..rows {
        let xr = &x[r * d_in..(r + 1) * d_in];
        let yr = &mut y[r * d_out..(r + 1) * d_out];
        // Output columns in register-sized blocks accumulated over the whole input, so each
        // output is loaded and stored once rather than once per input. 64 columns are eight
        // AVX registers: enough independent sums to hide the FMA latency; in 512-bit registers
        // that takes 128 or, where the columns allow (the EDN's gates are 192 wide), 192.
        let mut o = 0;
        if WIDEST {
            while o + 192 <= d_out {
                block::<M, 192>(xr, w, d_out, o, yr);
                o += 192;
            }
            while o + 128 <= d_out {
                block::<M, 128>(xr, w, d_out, o, yr);
                o += 128;
            }
        }
        while o + 64 <= d_out {
            block::<M, 64>(xr, w, d_out, o, yr);
            o += 64;
        }
        while o + 32 <= d_out {
            block::<M, 32>(xr, w, d_out, o, yr);
            o += 32;
        }
        while WIDEST && o + 16 <= d_out {
            block::<M, 16>(xr, w, d_out, o, yr);
            o += 16;
        }
        while o + 8 <= d_out {
            block::<M, 8>(xr, w, d_out, o, yr);
            o += 8;
        }
        for (c, y) in yr.iter_mut().enumerate().take(d_out).skip(o) {
            *y += column_dot::<M>(xr, w, d_out, c);
        }
    }
}

/// Column `o` of one row's product, for the narrow tails (the EDN's two outputs, the insertion
/// logit): eight partial sums, so the multiply-adds do not wait on each other.
#[inline(always)]
fn column_dot<M: MulAdd>(xr: &[f32], w: &[f32], d_out: usize, o: usize) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = xr.len() / 8;
    for c in 0..chunks {
        for (k, a) in acc.iter_mut().enumerate() {
            let i = c * 8 + k;
            *a = M::mul_add(xr[i], w[i * d_out + o], *a);
        }
    }
    let mut sum = acc.iter().sum::<f32>();
    for i in chunks * 8..xr.len() {
        sum = M::mul_add(xr[i], w[i * d_out + o], sum);
    }
    sum
}

/// Columns `o .. o + B` of `R` consecutive rows' products.
#[inline(always)]
fn block_rows<M: MulAdd, const R: usize, const B: usize>(
    xs: &[f32],
    d_in: usize,
    w: &[f32],
    d_out: usize,
    o: usize,
    ys: &mut [f32],
) {
    let mut acc = [[0.0f32; B]; R];
    for (q, a) in acc.iter_mut().enumerate() {
        a.copy_from_slice(&ys[q * d_out + o..q * d_out + o + B]);
    }
    // Checked once here, not per multiply-add: the checks and reloads of per-element indexing
    // were most of the loop's instructions.
    assert!(xs.len() >= R * d_in && o + B <= d_out && w.len() >= d_in * d_out);
    // No test for zero inputs here (as the one-row block has): building and testing the
    // vector of the rows' inputs cost more than the multiply-adds it could skip.
    for i in 0..d_in {
        // SAFETY: i < d_in and o + B <= d_out, so these B weights lie inside `w` (asserted
        // above); read once into registers for all R rows.
        let wr: [f32; B] =
            unsafe { std::ptr::read_unaligned(w.as_ptr().add(i * d_out + o).cast()) };
        for (q, acc) in acc.iter_mut().enumerate() {
            // SAFETY: q < R and i < d_in (asserted above).
            let a = unsafe { *xs.get_unchecked(q * d_in + i) };
            for k in 0..B {
                acc[k] = M::mul_add(a, wr[k], acc[k]);
            }
        }
    }
    for (q, a) in acc.iter().enumerate() {
        ys[q * d_out + o..q * d_out + o + B].copy_from_slice(a);
    }
}

/// Columns `o .. o + B` of one row's product.
#[inline(always)]
fn block<M: MulAdd, const B: usize>(xr: &[f32], w: &[f32], d_out: usize, o: usize, yr: &mut [f32]) {
    let mut acc = [0.0f32; B];
    acc.copy_from_slice(&yr[o..o + B]);
    // Checked once, not per multiply-add (see `block_rows`).
    assert!(o + B <= d_out && w.len() >= xr.len() * d_out);
    for (i, &a) in xr.iter().enumerate() {
        // Inputs are often exactly zero (unobserved steps, padding): skipping is exact.
        if a == 0.0 {
            continue;
        }
        // SAFETY: i < xr.len() and o + B <= d_out, so these B weights lie inside `w`.
        let wr: [f32; B] =
            unsafe { std::ptr::read_unaligned(w.as_ptr().add(i * d_out + o).cast()) };
        for k in 0..B {
            acc[k] = M::mul_add(a, wr[k], acc[k]);
        }
    }
    yr[o..o + B].copy_from_slice(&acc);
}

/// One GRU step from the gate pre-activations `gx`, `gh` (`[3h]` each, `z | r | n`):
/// `h = (1 - z) n + z h` with `n = tanh(gx_n + r gh_n)` (burn's `reset_after`).
pub fn gru_update(gx: &[f32], gh: &[f32], h: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if widest() {
        // SAFETY: the CPU has AVX-512F, AVX2 and FMA, checked just above.
        unsafe { gru_widest(gx, gh, h) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if wide() {
        // SAFETY: the CPU has AVX2 and FMA, checked just above.
        unsafe { gru_wide(gx, gh, h) };
        return;
    }
    gru_body::<Separate>(gx, gh, h)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gru_wide(gx: &[f32], gh: &[f32], h: &mut [f32]) {
    gru_body::<Fused>(gx, gh, h)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn gru_widest(gx: &[f32], gh: &[f32], h: &mut [f32]) {
    gru_body::<Fused>(gx, gh, h)
}

#[inline(always)]
fn gru_body<M: MulAdd>(gx: &[f32], gh: &[f32], h: &mut [f32]) {
    let n = h.len();
    let (gxz, rest) = gx[..3 * n].split_at(n);
    let (gxr, gxn) = rest.split_at(n);
    let (ghz, rest) = gh[..3 * n].split_at(n);
    let (ghr, ghn) = rest.split_at(n);
    // Blocks of LANES units, each step over the whole block: the chains of several vectors
    // interleave, where one unit at a time waits on its own chain's latency.
    let mut j = 0;
    while j + LANES <= n {
        let at = j..j + LANES;
        gru_block::<M, LANES>(
            &gxz[at.clone()],
            &gxr[at.clone()],
            &gxn[at.clone()],
            &ghz[at.clone()],
            &ghr[at.clone()],
            &ghn[at.clone()],
            &mut h[at],
        );
        j += LANES;
    }
    for j in j..n {
        gru_block::<M, 1>(
            &gxz[j..=j],
            &gxr[j..=j],
            &gxn[j..=j],
            &ghz[j..=j],
            &ghr[j..=j],
            &ghn[j..=j],
            &mut h[j..=j],
        );
    }
}

/// Units per block of [`gru_body`]: four AVX vectors.
const LANES: usize = 32;

#[inline(always)]
fn gru_block<M: MulAdd, const B: usize>(
    gxz: &[f32],
    gxr: &[f32],
    gxn: &[f32],
    ghz: &[f32],
    ghr: &[f32],
    ghn: &[f32],
    h: &mut [f32],
) {
    let (mut dz, mut dr, mut c) = ([0.0f32; B], [0.0f32; B], [0.0f32; B]);
    // σ(a) = 1 / (1 + e^-a): both gates from one division (divisions were most of this
    // loop's time), 1 / (d_z d_r) times the other's denominator.
    for k in 0..B {
        dz[k] = 1.0 + exp_with::<M>(-(gxz[k] + ghz[k]).clamp(-GATE_CLAMP, GATE_CLAMP));
    }
    for k in 0..B {
        dr[k] = 1.0 + exp_with::<M>(-(gxr[k] + ghr[k]).clamp(-GATE_CLAMP, GATE_CLAMP));
    }
    for k in 0..B {
        let both = 1.0 / (dz[k] * dr[k]);
        // r = 1 / d_r = d_z · both, then z = 1 / d_z = d_r · both in dz's place.
        let r = dz[k] * both;
        dz[k] = dr[k] * both;
        c[k] = M::mul_add(r, ghn[k], gxn[k]);
    }
    for v in c.iter_mut() {
        *v = tanh_with::<M>(*v);
    }
    for k in 0..B {
        // (1 - z) c + z h
        h[k] = M::mul_add(dz[k], h[k] - c[k], c[k]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_match_libm() {
        let mut worst = [0.0f32; 3];
        for i in -20_000..=20_000 {
            let x = i as f32 * 1e-3;
            worst[0] = worst[0].max(((exp(x) - x.exp()) / x.exp()).abs());
            worst[1] = worst[1].max((tanh(x) - x.tanh()).abs());
            worst[2] = worst[2].max((sigmoid(x) - 1.0 / (1.0 + (-x).exp())).abs());
        }
        assert!(worst[0] < 3e-7, "exp relative error {}", worst[0]);
        assert!(
            worst[1] < 3e-7 && worst[2] < 3e-7,
            "tanh, sigmoid {worst:?}"
        );
        assert_eq!(exp(-200.0), exp(-87.0));
        assert!(exp(200.0).is_finite() && sigmoid(-1e9) >= 0.0);
        assert!((tanh(f32::MAX) - 1.0).abs() < 1e-7 && (tanh(-1e30) + 1.0).abs() < 1e-7);
    }

    /// The AVX-512 build groups rows and columns differently, and must give the AVX2 build's
    /// bits (served trajectories do not depend on which of the two a CPU has).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_512_bit_build_gives_the_256_bit_builds_bits() {
        if !widest() {
            eprintln!("SKIP: this CPU has no AVX-512F");
            return;
        }
        for (d_in, d_out, rows) in [
            (11, 41, 1),
            (64, 192, 3),
            (32, 96, 7),
            (70, 64, 9),
            (5, 2, 6),
        ] {
            let x: Vec<f32> = (0..rows * d_in)
                .map(|i| {
                    if i % 5 == 0 {
                        0.0
                    } else {
                        (i as f32 * 0.37).sin()
                    }
                })
                .collect();
            let w: Vec<f32> = (0..d_in * d_out).map(|i| (i as f32 * 0.11).cos()).collect();
            let (mut a, mut b) = (vec![0.25f32; rows * d_out], vec![0.25f32; rows * d_out]);
            // SAFETY: both instruction sets are present (checked above).
            unsafe {
                matmul_widest(&x, rows, d_in, &w, d_out, &mut a);
                matmul_wide(&x, rows, d_in, &w, d_out, &mut b);
            }
            assert_eq!(a, b, "{rows} x {d_in} x {d_out}");
        }
        let g: Vec<f32> = (0..3 * 70).map(|i| (i as f32 * 0.23).sin() * 4.0).collect();
        let (mut h1, mut h2) = (vec![0.1f32; 70], vec![0.1f32; 70]);
        // SAFETY: as above.
        unsafe {
            gru_widest(&g, &g, &mut h1);
            gru_wide(&g, &g, &mut h2);
        }
        assert_eq!(h1, h2);
        let (mut t1, mut t2) = (g.clone(), g);
        // SAFETY: as above.
        unsafe {
            tanh_widest(&mut t1);
            tanh_wide(&mut t2);
        }
        assert_eq!(t1, t2);
    }

    #[test]
    fn the_wide_builds_compute_what_the_portable_ones_do() {
        let x: Vec<f32> = (0..3 * 7).map(|i| (i as f32 * 0.37).sin()).collect();
        let w: Vec<f32> = (0..7 * 13).map(|i| (i as f32 * 0.11).cos()).collect();
        let (mut a, mut b) = (vec![0.5f32; 3 * 13], vec![0.5f32; 3 * 13]);
        matmul_add(&x, 3, 7, &w, 13, &mut a);
        matmul_body::<Separate>(&x, 3, 7, &w, 13, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-5);
        }
        // Row pairs, the group of three (columns a multiple of 24), their column blocks and
        // the tails, and single rows, against the definition.
        for (d_in, d_out, rows) in [11, 41, 48]
            .into_iter()
            .flat_map(|d_out| [1, 2, 3, 4, 5, 6, 7, 9].map(|rows| (11, d_out, rows)))
        {
            let x: Vec<f32> = (0..rows * d_in)
                .map(|i| {
                    if i % 5 == 0 {
                        0.0
                    } else {
                        (i as f32 * 0.37).sin()
                    }
                })
                .collect();
            let w: Vec<f32> = (0..d_in * d_out).map(|i| (i as f32 * 0.11).cos()).collect();
            let mut y = vec![0.25f32; rows * d_out];
            matmul_add(&x, rows, d_in, &w, d_out, &mut y);
            for r in 0..rows {
                for o in 0..d_out {
                    let want: f32 = 0.25
                        + (0..d_in)
                            .map(|i| x[r * d_in + i] * w[i * d_out + o])
                            .sum::<f32>();
                    assert!((y[r * d_out + o] - want).abs() < 1e-4, "row {r} column {o}");
                }
            }
        }
        let x: Vec<f32> = (0..64).map(|i| (i as f32 * 0.37).sin()).collect();
        for len in [0, 5, 8, 21, 64] {
            let want: f32 = x[..len].iter().zip(&w[..len]).map(|(a, b)| a * b).sum();
            assert!(
                (dot(&x[..len], &w[..len]) - want).abs() < 1e-4,
                "length {len}"
            );
            assert!((dot_body::<Separate>(&x[..len], &w[..len]) - want).abs() < 1e-4);
        }
        let (mut h1, mut h2) = (vec![0.1f32; 7], vec![0.1f32; 7]);
        gru_update(&x, &x[..21], &mut h1);
        gru_body::<Separate>(&x, &x[..21], &mut h2);
        for (a, b) in h1.iter().zip(&h2) {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
    }
}
