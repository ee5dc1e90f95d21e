//! Plain f32 kernels for the tree search: a bounds-checked sgemm, an exp that
//! vectorises, LayerNorm and the activations. Reductions keep eight independent lanes
//! because the compiler may not reorder a float sum, and a single accumulator therefore
//! never vectorises.

use super::MparError;

/// Lanes of the hand-vectorised reductions (one AVX register of f32).
const LANES: usize = 8;

/// `C[m x n] = A[m x k] * B[k x n] + beta * C`, all row-major with the given row strides
/// (B is dense, row stride n). The lengths are checked, which is what makes the call into
/// `matrixmultiply` sound.
// The workspace denies unsafe code; this call into `matrixmultiply` is the one exception
// here, sound by the bounds checked below.
#[allow(clippy::too_many_arguments, unsafe_code)]
pub(crate) fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    a_stride: usize,
    b: &[f32],
    beta: f32,
    c: &mut [f32],
    c_stride: usize,
) -> Result<(), MparError> {
    if m == 0 || n == 0 {
        return Ok(());
    }
    let a_need = (m - 1) * a_stride + k;
    let c_need = (m - 1) * c_stride + n;
    if k > a_stride || n > c_stride || a.len() < a_need || b.len() < k * n || c.len() < c_need {
        return Err(MparError::Internal("gemm operand does not fit its buffer"));
    }
    // SAFETY: every element sgemm touches, A[i * a_stride + p], B[p * n + j] and
    // C[i * c_stride + j] for i < m, p < k, j < n, lies inside the slices (checked above);
    // C's strides (c_stride >= n, 1) never alias; A and B are only read and do not overlap
    // C because `c` is borrowed mutably while `a` and `b` are shared borrows.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            a_stride as isize,
            1,
            b.as_ptr(),
            n as isize,
            1,
            beta,
            c.as_mut_ptr(),
            c_stride as isize,
            1,
        );
    }
    Ok(())
}

/// `exp(x)` to about 2 ulp for x in [-87, 88], branch-free so that loops over it
/// vectorise (libm's `expf` was half the attention time in the prototype). Cephes'
/// polynomial after reducing by `n ln 2`; inputs are clamped so 2^n stays a normal number.
#[inline(always)]
pub(crate) fn exp_approx(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding and subtracting 1.5 * 2^23 rounds to the nearest integer in the default
    // rounding mode without a `round` instruction (not in baseline x86-64).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let r2 = r * r;
    let p = 1.987_569_1e-4_f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let y = p * r2 + r + 1.0;
    // The low bits of `t` hold n (t = 1.5 * 2^23 + n exactly), so 2^n's exponent field is
    // integer arithmetic on them; a float-to-int cast would instead be Rust's saturating
    // conversion, which does not vectorise.
    let bits = t.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127) << 23;
    y * f32::from_bits(bits)
}

/// Sum with eight lanes.
#[inline(always)]
pub(crate) fn sum(xs: &[f32]) -> f32 {
    let (chunks, rest) = xs.as_chunks::<LANES>();
    let mut acc = [0f32; LANES];
    for c in chunks {
        for i in 0..LANES {
            acc[i] += c[i];
        }
    }
    acc.iter().sum::<f32>() + rest.iter().sum::<f32>()
}

/// Dot product with eight lanes.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (ca, ra) = a[..n].as_chunks::<LANES>();
    let (cb, rb) = b[..n].as_chunks::<LANES>();
    let mut acc = [0f32; LANES];
    for (x, y) in ca.iter().zip(cb) {
        for i in 0..LANES {
            acc[i] += x[i] * y[i];
        }
    }
    acc.iter().sum::<f32>() + ra.iter().zip(rb).map(|(x, y)| x * y).sum::<f32>()
}

/// Normalises `x` to zero mean and unit variance into `out` (LayerNorm without its scale
/// and shift, which the tree folds into the following matmul).
#[inline(always)]
pub(crate) fn normalize(x: &[f32], out: &mut [f32], eps: f32) {
    let d = x.len() as f32;
    let mean = sum(x) / d;
    for (o, &v) in out.iter_mut().zip(x) {
        *o = v - mean;
    }
    let var = dot(&out[..x.len()], &out[..x.len()]) / d;
    let inv = 1.0 / (var + eps).sqrt();
    for o in out.iter_mut().take(x.len()) {
        *o *= inv;
    }
}

#[inline(always)]
pub(crate) fn relu(x: f32) -> f32 {
    x.max(0.0)
}

#[inline(always)]
pub(crate) fn silu(x: f32) -> f32 {
    x / (1.0 + exp_approx(-x))
}

/// The tanh approximation of GELU, as candle's `gelu`; `tanh(u) = 1 - 2 / (exp(2u) + 1)`.
#[inline(always)]
pub(crate) fn gelu_tanh(x: f32) -> f32 {
    const SQRT_2_OVER_PI: f32 = 0.797_884_6;
    let u = SQRT_2_OVER_PI * x * (1.0 + 0.044_715 * x * x);
    let tanh = 1.0 - 2.0 / (exp_approx(2.0 * u) + 1.0);
    0.5 * x * (1.0 + tanh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_approx_matches_libm() {
        let mut worst = 0f32;
        let mut x = -80.0f32;
        while x < 80.0 {
            let rel = (exp_approx(x) - x.exp()).abs() / x.exp();
            worst = worst.max(rel);
            x += 0.013;
        }
        assert!(worst < 1e-6, "relative error {worst}");
        assert_eq!(exp_approx(-1e9), exp_approx(-87.0));
        assert!(exp_approx(-1e9) < 1e-37);
    }

    #[test]
    fn lane_reductions_equal_plain_sums() {
        let a: Vec<f32> = (0..37).map(|i| i as f32 * 0.5 - 3.0).collect();
        let b: Vec<f32> = (0..37).map(|i| 1.0 - i as f32 * 0.25).collect();
        let plain: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - plain).abs() < 1e-3);
        assert!((sum(&a) - a.iter().sum::<f32>()).abs() < 1e-4);
    }

    #[test]
    fn gemm_checks_bounds_and_multiplies() {
        let a = [1.0, 2.0, 0.0, 3.0, 4.0, 0.0]; // 2 x 2, stride 3
        let b = [1.0, 0.0, 1.0, 0.0, 1.0, 1.0]; // 2 x 3
        let mut c = [10.0f32; 6];
        gemm(2, 2, 3, &a, 3, &b, 1.0, &mut c, 3).unwrap();
        assert_eq!(c, [11.0, 12.0, 13.0, 13.0, 14.0, 17.0]);
        assert!(gemm(3, 2, 3, &a, 3, &b, 0.0, &mut c, 3).is_err());
    }
}
