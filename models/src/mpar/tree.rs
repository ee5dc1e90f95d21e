//! MPAR as a tree search over the candidates' shared prefixes.
//!
//! The QPM is causal, so a future token's activations depend only on the history and the
//! actions up to it: every candidate with the same first `k + 1` deltas has the same
//! activations at step `k`. Those form an m-ary tree with `m^(k+1)` distinct nodes at level
//! `k` (9,840 nodes for 3^8 candidates instead of 52,488 tokens). The search runs:
//!
//! 1. the history through every layer once, keeping its keys and values;
//! 2. one batched pass per level over its nodes, each attending to the history, the
//!    cached keys and values of its ancestors (`node / m^j` at `j` levels up) and itself;
//!    at the last layer, interior nodes compute only their keys and values (their output
//!    is read by nobody);
//! 3. the leaves' final LayerNorm and head, Eq. 12 over them, and one single-node pass per
//!    level along the chosen path for its intermediate predictions.
//!
//! Weights come from [`Qpm::export_weights`](crate::qpm::Qpm::export_weights), folded for
//! speed: LayerNorm scales and shifts into the next matmul, biases into the matmul as an
//! extra row (against a constant 1 column), `1/sqrt(head_dim)` into the queries, and the
//! query/key/value columns reordered head-interleaved (`e * heads + h`) so that per-head
//! dot products are plain vertical vector operations.

use super::kernels::{dot, exp_approx, gelu_tanh, gemm, normalize, relu, silu};
use super::{check_query, refinement, select, MparConfig, MparError, MparQuery, Refinement};
use crate::qpm::{
    Activation, DenseWeights, LayerNormWeights, QpmVariant, QpmWeights, ACTION_DIM, LAYER_NORM_EPS,
};

/// Rows of a level processed together, small enough that a block's activations stay in
/// the L2 cache, large enough for the sgemm to run at speed.
const BLOCK: usize = 256;
/// Levels with fewer nodes run on one thread: below this the spawn costs more than it saves.
const MIN_SPLIT: usize = 243;

#[derive(Debug, Clone)]
struct FoldedLayer {
    /// (d + 1) x d: LN1 folded, interleaved, scaled by 1/sqrt(head_dim).
    wq: Vec<f32>,
    /// (d + 1) x 2d: LN1 folded, `[k | v]`, each interleaved.
    wkv: Vec<f32>,
    /// (d + 1) x d: rows in interleaved order.
    wo: Vec<f32>,
    /// (d + 1) x f: LN2 folded.
    wup: Vec<f32>,
    /// (f + 1) x d.
    wdown: Vec<f32>,
}

#[derive(Debug, Clone)]
struct Folded {
    history: usize,
    d: usize,
    heads: usize,
    f: usize,
    activation: Activation,
    variant: QpmVariant,
    eps: f32,
    action_mean: [f32; ACTION_DIM],
    action_std: [f32; ACTION_DIM],
    q_offset_g: f32,
    q_scale_g: f32,
    hist_embed: DenseWeights,
    future_embed: DenseWeights,
    pos: Vec<f32>,
    layers: Vec<FoldedLayer>,
    head_w: Vec<f32>,
    head_b: f32,
}

/// The original index of interleaved column `c` (`c = e * heads + h` holds `h * hd + e`).
fn interleaved(d: usize, heads: usize) -> Vec<usize> {
    let hd = d / heads;
    (0..d).map(|c| (c % heads) * hd + c / heads).collect()
}

/// `(in + 1) x cols` row-major: row `r < in` is input `in_rows[r]` of the layer, the last
/// row the bias; column `c` is output `out_cols[c]`; an optional LayerNorm before the
/// layer is folded in (`W diag(gamma)`, bias `b + W beta`).
fn fold(
    w: &DenseWeights,
    ln: Option<&LayerNormWeights>,
    in_rows: &[usize],
    out_cols: &[usize],
    scale: f32,
) -> Result<Vec<f32>, MparError> {
    let (n_in, n_out) = (w.in_dim, w.out_dim);
    if w.weight.len() != n_in * n_out
        || w.bias.len() != n_out
        || in_rows.len() != n_in
        || in_rows.iter().chain(out_cols).any(|&i| i >= n_in.max(n_out))
        || out_cols.iter().any(|&o| o >= n_out)
        || ln.is_some_and(|l| l.weight.len() != n_in || l.bias.len() != n_in)
    {
        return Err(MparError::Internal("exported weights have inconsistent shapes"));
    }
    let cols = out_cols.len();
    let mut b = vec![0f32; (n_in + 1) * cols];
    for (c, &o) in out_cols.iter().enumerate() {
        let row = &w.weight[o * n_in..(o + 1) * n_in];
        let mut bias = w.bias[o];
        for (r, &i) in in_rows.iter().enumerate() {
            let gamma = ln.map_or(1.0, |l| l.weight[i]);
            b[r * cols + c] = row[i] * gamma * scale;
        }
        if let Some(l) = ln {
            bias += dot(row, &l.bias);
        }
        b[n_in * cols + c] = bias * scale;
    }
    Ok(b)
}

impl Folded {
    fn new(w: &QpmWeights) -> Result<Self, MparError> {
        let cfg = &w.config;
        cfg.validate()?;
        let (d, heads, f) = (cfg.d_model, cfg.heads, cfg.ffn_dim());
        let ident_d: Vec<usize> = (0..d).collect();
        let ident_f: Vec<usize> = (0..f).collect();
        let inter = interleaved(d, heads);
        let q_cols: Vec<usize> = inter.clone();
        let kv_cols: Vec<usize> =
            inter.iter().map(|&i| d + i).chain(inter.iter().map(|&i| 2 * d + i)).collect();
        let q_scale = 1.0 / (cfg.head_dim() as f32).sqrt();
        if w.layers.len() != cfg.layers {
            return Err(MparError::Internal("exported layer count differs from config"));
        }
        let layers = w
            .layers
            .iter()
            .map(|l| {
                Ok(FoldedLayer {
                    wq: fold(&l.qkv, Some(&l.ln1), &ident_d, &q_cols, q_scale)?,
                    wkv: fold(&l.qkv, Some(&l.ln1), &ident_d, &kv_cols, 1.0)?,
                    wo: fold(&l.out, None, &inter, &ident_d, 1.0)?,
                    wup: fold(&l.up, Some(&l.ln2), &ident_d, &ident_f, 1.0)?,
                    wdown: fold(&l.down, None, &ident_f, &ident_d, 1.0)?,
                })
            })
            .collect::<Result<Vec<_>, MparError>>()?;
        let head = fold(&w.head, Some(&w.ln_f), &ident_d, &[0], 1.0)?;
        let t = cfg.sequence_len();
        if w.pos.len() != t * d
            || w.hist_embed.weight.len() != d * (1 + ACTION_DIM)
            || w.hist_embed.bias.len() != d
            || w.future_embed.weight.len() != d * ACTION_DIM
            || w.future_embed.bias.len() != d
        {
            return Err(MparError::Internal("exported embeddings have inconsistent shapes"));
        }
        let n = &w.normalizer;
        Ok(Self {
            history: cfg.history,
            d,
            heads,
            f,
            activation: cfg.activation,
            variant: cfg.variant,
            eps: LAYER_NORM_EPS as f32,
            action_mean: n.action_mean,
            action_std: n.action_std,
            q_offset_g: n.quantity_offset_g,
            q_scale_g: n.quantity_scale_g,
            hist_embed: w.hist_embed.clone(),
            future_embed: w.future_embed.clone(),
            pos: w.pos.clone(),
            layers,
            head_w: head[..d].to_vec(),
            head_b: head[d],
        })
    }

    /// `W input + b + pos[position]` into `out` (d).
    fn embed(&self, dense: &DenseWeights, input: &[f32], position: usize, out: &mut [f32]) {
        let d = self.d;
        let pos = &self.pos[position * d..(position + 1) * d];
        for (o, out_v) in out.iter_mut().enumerate().take(d) {
            let row = &dense.weight[o * dense.in_dim..(o + 1) * dense.in_dim];
            *out_v =
                row.iter().zip(input).map(|(w, x)| w * x).sum::<f32>() + dense.bias[o] + pos[o];
        }
    }

    fn normalized_action(&self, a: &[f32; ACTION_DIM]) -> [f32; ACTION_DIM] {
        let mut n = [0f32; ACTION_DIM];
        for j in 0..ACTION_DIM {
            n[j] = (a[j] - self.action_mean[j]) / self.action_std[j];
        }
        n
    }

    #[inline(always)]
    fn activate(&self, xs: &mut [f32]) {
        match self.activation {
            Activation::Relu => xs.iter_mut().for_each(|x| *x = relu(*x)),
            Activation::Silu => xs.iter_mut().for_each(|x| *x = silu(*x)),
            Activation::Gelu => xs.iter_mut().for_each(|x| *x = gelu_tanh(*x)),
        }
    }

    /// A predicted quantity, grams, from the head's normalised output.
    fn quantity_g(&self, y: f32, q_now_g: f32) -> f32 {
        let raw = y * self.q_scale_g + self.q_offset_g;
        match self.variant {
            QpmVariant::Delta => q_now_g + raw,
            QpmVariant::Absolute => raw,
        }
    }
}

/// Per-thread buffers for one block of rows.
#[derive(Debug, Clone)]
struct Scratch {
    /// BLOCK x d residual stream.
    x: Vec<f32>,
    /// BLOCK x (d + 1): normalised rows and a constant 1 (the bias row's partner).
    ln: Vec<f32>,
    /// BLOCK x d queries.
    q: Vec<f32>,
    /// BLOCK x (d + 1): attention output and a constant 1.
    att: Vec<f32>,
    /// BLOCK x (f + 1): feed-forward hidden and a constant 1.
    hid: Vec<f32>,
    /// (H + K) x heads attention weights of one row.
    scores: Vec<f32>,
    maxes: Vec<f32>,
    inv_sums: Vec<f32>,
}

fn with_ones(rows: usize, width: usize) -> Vec<f32> {
    let mut v = vec![0f32; rows * (width + 1)];
    for r in 0..rows {
        v[r * (width + 1) + width] = 1.0;
    }
    v
}

impl Scratch {
    fn new(net: &Folded, tokens: usize) -> Self {
        let (d, f) = (net.d, net.f);
        let rows = BLOCK.max(net.history);
        Self {
            x: vec![0f32; rows * d],
            ln: with_ones(rows, d),
            q: vec![0f32; rows * d],
            att: with_ones(rows, d),
            hid: with_ones(rows, f),
            scores: vec![0f32; tokens * net.heads],
            maxes: vec![0f32; net.heads],
            inv_sums: vec![0f32; net.heads],
        }
    }
}

/// Where a row's keys and values are: the history's (`None` when the rows themselves are
/// the history), the ancestors' rows, and the row's own.
#[derive(Clone, Copy)]
struct KeySource<'a> {
    /// `[layer]`: H x 2d.
    hist: Option<&'a [Vec<f32>]>,
    /// Levels above the current one, each `[layer]`: nodes x 2d.
    prev: &'a [Vec<Vec<f32>>],
    level: usize,
    /// `m^j` for j = 0..=K.
    pows: &'a [usize],
}

/// Lanes of the vectorised attention loops (one AVX register of f32).
const LANES: usize = 8;
/// Most tree levels (MPAR steps) supported: bounds the per-row ancestor list.
pub(crate) const MAX_STEPS: usize = 32;

/// Most keys one row attends to (history plus steps), which bounds its key list.
pub(crate) const MAX_KEYS: usize = 64;

/// Softmax attention of one interleaved query over `keys` into `out` (d).
///
/// `NH` is the head count when it divides [`LANES`] (lane `i` of a chunk of eight then
/// always belongs to head `i % NH`, so every loop is a plain vertical vector operation),
/// or 0 for any other count (scalar loops over `nh` heads).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn attend<const NH: usize>(
    q: &[f32],
    keys: &[&[f32]],
    d: usize,
    nh: usize,
    scores: &mut [f32],
    maxes: &mut [f32],
    inv_sums: &mut [f32],
    out: &mut [f32],
) {
    let two_d = 2 * d;
    let n = keys.len();
    let s = &mut scores[..n * nh];
    let out = &mut out[..d];
    if NH == 0 {
        let (maxes, inv_sums) = (&mut maxes[..nh], &mut inv_sums[..nh]);
        for (j, row) in keys.iter().enumerate() {
            let sj = &mut s[j * nh..(j + 1) * nh];
            sj.fill(0.0);
            for (qc, kc) in q.chunks_exact(nh).zip(row[..d].chunks_exact(nh)) {
                for h in 0..nh {
                    sj[h] += qc[h] * kc[h];
                }
            }
        }
        maxes.fill(f32::NEG_INFINITY);
        for chunk in s.chunks_exact(nh) {
            for h in 0..nh {
                maxes[h] = maxes[h].max(chunk[h]);
            }
        }
        for chunk in s.chunks_exact_mut(nh) {
            for h in 0..nh {
                chunk[h] = exp_approx(chunk[h] - maxes[h]);
            }
        }
        inv_sums.fill(0.0);
        for chunk in s.chunks_exact(nh) {
            for h in 0..nh {
                inv_sums[h] += chunk[h];
            }
        }
        out.fill(0.0);
        let s: &[f32] = s;
        for (j, row) in keys.iter().enumerate() {
            let p = &s[j * nh..(j + 1) * nh];
            for (oc, vc) in out.chunks_exact_mut(nh).zip(row[d..].chunks_exact(nh)) {
                for h in 0..nh {
                    oc[h] += p[h] * vc[h];
                }
            }
        }
        for chunk in out.chunks_exact_mut(nh) {
            for h in 0..nh {
                chunk[h] /= inv_sums[h];
            }
        }
        return;
    }
    // Scores: eight products per step, folded into heads at the end. Fixed-size chunks
    // (`as_chunks`) make each step one vector operation; iterator chunks left the
    // compiler a loop it vectorised only from 64 elements up, i.e. never at d = 32.
    let (q_chunks, q_rest) = q.as_chunks::<LANES>();
    for (j, row) in keys.iter().enumerate() {
        let (k_chunks, k_rest) = row[..d].as_chunks::<LANES>();
        let mut acc = [0f32; LANES];
        for (qc, kc) in q_chunks.iter().zip(k_chunks) {
            for i in 0..LANES {
                acc[i] += qc[i] * kc[i];
            }
        }
        let mut head = [0f32; LANES];
        for i in 0..LANES {
            head[i % NH] += acc[i];
        }
        for (i, (a, b)) in q_rest.iter().zip(k_rest).enumerate() {
            head[i % NH] += a * b;
        }
        s[j * NH..(j + 1) * NH].copy_from_slice(&head[..NH]);
    }
    // Softmax per head over the keys; `s` is (key, head) so chunks of eight follow the
    // lane pattern too.
    let (s_chunks, s_rest) = s.as_chunks::<LANES>();
    let mut lane_max = [f32::NEG_INFINITY; LANES];
    for c in s_chunks {
        for i in 0..LANES {
            lane_max[i] = lane_max[i].max(c[i]);
        }
    }
    for (i, &v) in s_rest.iter().enumerate() {
        lane_max[i] = lane_max[i].max(v);
    }
    let mut head_max = [f32::NEG_INFINITY; LANES];
    for i in 0..LANES {
        head_max[i % NH] = head_max[i % NH].max(lane_max[i]);
    }
    let mut pattern = [0f32; LANES];
    for i in 0..LANES {
        pattern[i] = head_max[i % NH];
    }
    let mut lane_sum = [0f32; LANES];
    let (s_chunks, s_rest) = s.as_chunks_mut::<LANES>();
    for c in s_chunks {
        for i in 0..LANES {
            c[i] = exp_approx(c[i] - pattern[i]);
            lane_sum[i] += c[i];
        }
    }
    for (i, v) in s_rest.iter_mut().enumerate() {
        *v = exp_approx(*v - pattern[i]);
        lane_sum[i] += *v;
    }
    let mut head_sum = [0f32; LANES];
    for i in 0..LANES {
        head_sum[i % NH] += lane_sum[i];
    }
    // Values, unnormalised, then one scale per head.
    out.fill(0.0);
    let s: &[f32] = s;
    let (out_chunks, out_rest) = out.as_chunks_mut::<LANES>();
    for (j, row) in keys.iter().enumerate() {
        let mut p = [0f32; LANES];
        for i in 0..LANES {
            p[i] = s[j * NH + i % NH];
        }
        let (v_chunks, v_rest) = row[d..two_d].as_chunks::<LANES>();
        for (oc, vc) in out_chunks.iter_mut().zip(v_chunks) {
            for i in 0..LANES {
                oc[i] += p[i] * vc[i];
            }
        }
        for (i, (o, &vv)) in out_rest.iter_mut().zip(v_rest).enumerate() {
            *o += p[i] * vv;
        }
    }
    let mut scale = [0f32; LANES];
    for i in 0..LANES {
        scale[i] = 1.0 / head_sum[i % NH];
    }
    for c in out_chunks.iter_mut() {
        for i in 0..LANES {
            c[i] *= scale[i];
        }
    }
    for (i, v) in out_rest.iter_mut().enumerate() {
        *v *= scale[i];
    }
    let _ = (maxes, inv_sums);
}

/// What [`run_rows`] runs: `rows` rows whose embeddings are already in the scratch's `x`,
/// the first being node `first_node` of the level (unused for the history). With
/// `full_last`, the last layer and the head run too; otherwise the last layer stops after
/// the keys and values (nobody reads an interior node's output).
#[derive(Clone, Copy)]
struct RowsJob<'a> {
    net: &'a Folded,
    src: KeySource<'a>,
    first_node: usize,
    rows: usize,
    full_last: bool,
}

/// Runs a [`RowsJob`] through every layer. `kv_dst[l]` receives the rows' keys and values
/// at layer `l` (rows x 2d); with `full_last`, `head_out` the normalised predictions.
///
/// Dispatches once per call to a copy specialised for the head count and, where the CPU
/// has it, compiled for AVX2 (the crate is built for baseline x86-64, SSE2, so without
/// this the row-wise loops run four lanes wide; the sgemm dispatches by itself).
fn run_rows(
    job: RowsJob,
    sc: &mut Scratch,
    kv_dst: &mut [&mut [f32]],
    head_out: &mut [f32],
) -> Result<(), MparError> {
    match job.net.heads {
        1 => dispatch::<1>(job, sc, kv_dst, head_out),
        2 => dispatch::<2>(job, sc, kv_dst, head_out),
        4 => dispatch::<4>(job, sc, kv_dst, head_out),
        8 => dispatch::<8>(job, sc, kv_dst, head_out),
        _ => dispatch::<0>(job, sc, kv_dst, head_out),
    }
}

// The workspace denies unsafe code; calling the AVX2 build after detecting AVX2 is sound.
#[inline(always)]
#[allow(unsafe_code)]
fn dispatch<const NH: usize>(
    job: RowsJob,
    sc: &mut Scratch,
    kv_dst: &mut [&mut [f32]],
    head_out: &mut [f32],
) -> Result<(), MparError> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the only requirement for calling a function compiled with
        // `target_feature(enable = "avx2")` is that the CPU has AVX2, checked just above.
        return unsafe { run_rows_avx2::<NH>(job, sc, kv_dst, head_out) };
    }
    run_rows_impl::<NH>(job, sc, kv_dst, head_out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_rows_avx2<const NH: usize>(
    job: RowsJob,
    sc: &mut Scratch,
    kv_dst: &mut [&mut [f32]],
    head_out: &mut [f32],
) -> Result<(), MparError> {
    run_rows_impl::<NH>(job, sc, kv_dst, head_out)
}

/// The body of [`run_rows`]; `NH` is the head count, or 0 for "read it from the model".
#[inline(always)]
fn run_rows_impl<const NH: usize>(
    job: RowsJob,
    sc: &mut Scratch,
    kv_dst: &mut [&mut [f32]],
    head_out: &mut [f32],
) -> Result<(), MparError> {
    let RowsJob { net, src, first_node, rows, full_last } = job;
    let (d, f) = (net.d, net.f);
    let nh = if NH > 0 { NH } else { net.heads };
    let n_layers = net.layers.len();
    let Scratch { x, ln, q, att, hid, scores, maxes, inv_sums } = sc;
    for (l, layer) in net.layers.iter().enumerate() {
        let last = l + 1 == n_layers;
        for r in 0..rows {
            normalize(&x[r * d..(r + 1) * d], &mut ln[r * (d + 1)..], net.eps);
        }
        let dst = kv_dst.get_mut(l).ok_or(MparError::Internal("missing key/value buffer"))?;
        gemm(rows, d + 1, 2 * d, ln, d + 1, &layer.wkv, 0.0, dst, 2 * d)?;
        if last && !full_last {
            break;
        }
        gemm(rows, d + 1, d, ln, d + 1, &layer.wq, 0.0, q, d)?;
        let own: &[f32] = dst;
        let hist_l = match src.hist {
            Some(hist) => {
                Some(hist.get(l).ok_or(MparError::Internal("missing history keys"))?.as_slice())
            }
            None => None,
        };
        let level = src.level;
        // The ancestors' key/value rows of the current node, advanced like an odometer
        // from row to row (a division per ancestor and row measured as a visible cost).
        let mut digits = [0usize; MAX_STEPS];
        let mut prefix = [0usize; MAX_STEPS];
        let m = src.pows.get(1).copied().unwrap_or(1);
        for i in 0..level {
            prefix[i] = first_node / src.pows[level - i];
            digits[i + 1] = (first_node / src.pows[level - i - 1]) % m;
        }
        // The row's key list: the history (or, for history rows, the whole block) first,
        // shared by all rows, then the ancestors and the row itself.
        let mut keys: [&[f32]; MAX_KEYS] = [&[]; MAX_KEYS];
        let block = hist_l.unwrap_or(&own[..rows * 2 * d]);
        let n_block = block.len() / (2 * d);
        for (slot, row) in keys.iter_mut().zip(block.chunks_exact(2 * d)) {
            *slot = row;
        }
        for r in 0..rows {
            if r > 0 && level > 0 {
                // node = first_node + r: add one to the last digit and carry; every
                // prefix that contains the digit that finally went up moves to the next
                // node (digit 0, the root level's, is not tracked: p == 0 means it).
                let mut p = level;
                loop {
                    digits[p] += 1;
                    if digits[p] < m {
                        break;
                    }
                    digits[p] = 0;
                    p -= 1;
                    if p == 0 {
                        break;
                    }
                }
                for a in &mut prefix[p..level] {
                    *a += 1;
                }
            }
            let n_keys = if hist_l.is_some() {
                for i in 0..level {
                    let a = prefix[i];
                    keys[n_block + i] = &src.prev[i][l][a * 2 * d..(a + 1) * 2 * d];
                }
                keys[n_block + level] = &own[r * 2 * d..(r + 1) * 2 * d];
                n_block + level + 1
            } else {
                n_block
            };
            let qr = &q[r * d..(r + 1) * d];
            let out = &mut att[r * (d + 1)..r * (d + 1) + d];
            attend::<NH>(qr, &keys[..n_keys], d, nh, scores, maxes, inv_sums, out);
        }
        gemm(rows, d + 1, d, att, d + 1, &layer.wo, 1.0, x, d)?;
        for r in 0..rows {
            normalize(&x[r * d..(r + 1) * d], &mut ln[r * (d + 1)..], net.eps);
        }
        gemm(rows, d + 1, f, ln, d + 1, &layer.wup, 0.0, hid, f + 1)?;
        for r in 0..rows {
            net.activate(&mut hid[r * (f + 1)..r * (f + 1) + f]);
        }
        gemm(rows, f + 1, d, hid, f + 1, &layer.wdown, 1.0, x, d)?;
    }
    if full_last {
        for (r, out) in head_out.iter_mut().enumerate().take(rows) {
            let row = &mut ln[r * (d + 1)..r * (d + 1) + d];
            normalize(&x[r * d..(r + 1) * d], row, net.eps);
            *out = dot(row, &net.head_w) + net.head_b;
        }
    }
    Ok(())
}

/// Runs nodes `first..first + count` of `level` in blocks; `kv[l]` covers exactly those
/// nodes, as does `leaf` (normalised head outputs) when it is given.
#[allow(clippy::too_many_arguments)]
fn run_range(
    net: &Folded,
    sc: &mut Scratch,
    src: &KeySource,
    embeds: &[f32],
    m: usize,
    first: usize,
    count: usize,
    mut kv: Vec<&mut [f32]>,
    mut leaf: Option<&mut [f32]>,
) -> Result<(), MparError> {
    let d = net.d;
    let mut done = 0;
    while done < count {
        let rows = BLOCK.min(count - done);
        for r in 0..rows {
            let j = (first + done + r) % m;
            sc.x[r * d..(r + 1) * d].copy_from_slice(&embeds[j * d..(j + 1) * d]);
        }
        let mut dst: Vec<&mut [f32]> =
            kv.iter_mut().map(|buf| &mut buf[done * 2 * d..(done + rows) * 2 * d]).collect();
        let mut none: [f32; 0] = [];
        let (full, out) = match leaf.as_deref_mut() {
            Some(l) => (true, &mut l[done..done + rows]),
            None => (false, &mut none[..]),
        };
        let job = RowsJob { net, src: *src, first_node: first + done, rows, full_last: full };
        run_rows(job, sc, &mut dst, out)?;
        done += rows;
    }
    Ok(())
}

/// MPAR's tree search on plain f32 weights; reusable (its buffers are allocated once).
#[derive(Debug, Clone)]
pub struct TreeMpar {
    net: Folded,
    cfg: MparConfig,
    /// One per thread.
    scratch: Vec<Scratch>,
    /// `[layer]`: H x 2d.
    hist_kv: Vec<Vec<f32>>,
    /// `[level][layer]`: m^(level+1) x 2d.
    levels: Vec<Vec<Vec<f32>>>,
    /// `[level]`: m x d embeddings of the level's candidate tokens.
    embeds: Vec<Vec<f32>>,
    /// Normalised head output per leaf, then the predicted final quantity, grams.
    leaf_g: Vec<f32>,
    pows: Vec<usize>,
    /// `[layer]`: one row's keys and values for the path pass.
    path_kv: Vec<Vec<f32>>,
}

impl TreeMpar {
    /// Prepares the search for a QPM's exported weights.
    pub fn new(weights: &QpmWeights, cfg: MparConfig) -> Result<Self, MparError> {
        cfg.validate(weights.config.horizon)?;
        let net = Folded::new(weights)?;
        if net.history + cfg.horizon > MAX_KEYS || cfg.horizon > MAX_STEPS {
            return Err(MparError::Config(format!(
                "the tree search supports at most {MAX_KEYS} history and future tokens and \
                 {MAX_STEPS} steps, not {} and {}",
                net.history + cfg.horizon,
                cfg.horizon
            )));
        }
        let m = cfg.deltas.len();
        let n_leaves = cfg.candidates().ok_or(MparError::Internal("candidate count"))?;
        let d = net.d;
        let n_layers = net.layers.len();
        let tokens = net.history + cfg.horizon;
        let scratch = (0..cfg.threads).map(|_| Scratch::new(&net, tokens)).collect();
        let mut pows = vec![1usize; cfg.horizon + 1];
        for j in 1..pows.len() {
            pows[j] = pows[j - 1] * m;
        }
        let levels =
            (0..cfg.horizon).map(|k| vec![vec![0f32; pows[k + 1] * 2 * d]; n_layers]).collect();
        Ok(Self {
            scratch,
            hist_kv: vec![vec![0f32; net.history * 2 * d]; n_layers],
            levels,
            embeds: vec![vec![0f32; m * d]; cfg.horizon],
            leaf_g: vec![0f32; n_leaves],
            pows,
            path_kv: vec![vec![0f32; 2 * d]; n_layers],
            net,
            cfg,
        })
    }

    pub fn config(&self) -> &MparConfig {
        &self.cfg
    }

    /// Every candidate's predicted final quantity from the last [`TreeMpar::refine`],
    /// grams.
    pub fn leaf_finals_g(&self) -> &[f32] {
        &self.leaf_g
    }

    /// Refines `query.proposal`'s first action.
    pub fn refine(&mut self, query: &MparQuery) -> Result<Refinement, MparError> {
        check_query(query, self.net.history, self.cfg.horizon)?;
        self.run_history(query)?;
        self.embed_levels(query);
        for level in 0..self.cfg.horizon {
            self.run_level(level)?;
        }
        let q_now = query.history.q_now_g;
        for y in self.leaf_g.iter_mut() {
            *y = self.net.quantity_g(*y, q_now);
        }
        let j = select(
            &self.leaf_g,
            query.target_g,
            self.cfg.unrefined_candidate(),
            self.cfg.tie_band_g,
        )?;
        let path = self.path(j, q_now)?;
        Ok(refinement(&self.cfg, query, &self.leaf_g, j, path))
    }

    fn run_history(&mut self, query: &MparQuery) -> Result<(), MparError> {
        let net = &self.net;
        let d = net.d;
        let h = query.history;
        let sc = self.scratch.first_mut().ok_or(MparError::Internal("no scratch"))?;
        for i in 0..net.history {
            let q = match net.variant {
                QpmVariant::Delta => h.hist_dq_g[i],
                QpmVariant::Absolute => h.hist_dq_g[i] + h.q_now_g,
            };
            let mut input = [0f32; 1 + ACTION_DIM];
            input[0] = (q - net.q_offset_g) / net.q_scale_g;
            input[1..].copy_from_slice(&net.normalized_action(&h.hist_actions[i]));
            net.embed(&net.hist_embed, &input, i, &mut sc.x[i * d..(i + 1) * d]);
        }
        let src = KeySource { hist: None, prev: &[], level: 0, pows: &self.pows };
        let mut dst: Vec<&mut [f32]> = self.hist_kv.iter_mut().map(|v| &mut v[..]).collect();
        let job = RowsJob { net, src, first_node: 0, rows: net.history, full_last: false };
        run_rows(job, sc, &mut dst, &mut [])
    }

    fn embed_levels(&mut self, query: &MparQuery) {
        let net = &self.net;
        let d = net.d;
        let dim = self.cfg.dimension.index();
        for (k, emb) in self.embeds.iter_mut().enumerate() {
            for (j, &delta) in self.cfg.deltas.iter().enumerate() {
                let mut a = query.proposal[k];
                a[dim] += delta;
                let input = net.normalized_action(&a);
                net.embed(&net.future_embed, &input, net.history + k, &mut emb[j * d..(j + 1) * d]);
            }
        }
    }

    fn run_level(&mut self, level: usize) -> Result<(), MparError> {
        let net = &self.net;
        let d = net.d;
        let m = self.cfg.deltas.len();
        let nodes = self.pows[level + 1];
        let is_leaf = level + 1 == self.cfg.horizon;
        let threads = if nodes >= MIN_SPLIT { self.cfg.threads.min(nodes) } else { 1 };
        let part = nodes.div_ceil(threads);
        let (prev, rest) = self.levels.split_at_mut(level);
        let cur = rest.first_mut().ok_or(MparError::Internal("missing level buffer"))?;
        let mut per_thread: Vec<Vec<&mut [f32]>> = (0..threads).map(|_| Vec::new()).collect();
        for buf in cur.iter_mut() {
            for (t, chunk) in buf.chunks_mut(part * 2 * d).enumerate() {
                per_thread[t].push(chunk);
            }
        }
        let mut leaves: Vec<Option<&mut [f32]>> = if is_leaf {
            self.leaf_g.chunks_mut(part).map(Some).collect()
        } else {
            (0..threads).map(|_| None).collect()
        };
        leaves.resize_with(threads, || None);
        let hist_kv = &self.hist_kv;
        let pows = &self.pows[..];
        let prev: &[Vec<Vec<f32>>] = prev;
        let embeds = &self.embeds[level][..];
        let src = KeySource { hist: Some(hist_kv), prev, level, pows };
        let work = per_thread
            .into_iter()
            .zip(leaves)
            .zip(self.scratch.iter_mut())
            .enumerate()
            .map(|(t, ((kv, leaf), sc))| (t, kv, leaf, sc));
        let run = |(t, kv, leaf, sc): (
            usize,
            Vec<&mut [f32]>,
            Option<&mut [f32]>,
            &mut Scratch,
        )|
         -> Result<(), MparError> {
            let first = t * part;
            let count = part.min(nodes - first);
            run_range(net, sc, &src, embeds, m, first, count, kv, leaf)
        };
        std::thread::scope(|s| {
            let mut work = work;
            let own = work.next();
            let handles: Vec<_> = work.map(|w| s.spawn(move || run(w))).collect();
            let mut result = own.map_or(Ok(()), run);
            for h in handles {
                let r = h.join().map_err(|_| MparError::Worker).and_then(|r| r);
                if result.is_ok() {
                    result = r;
                }
            }
            result
        })
    }

    /// The chosen candidate's predicted quantities at every step: one single-node pass per
    /// level along its path, the caches of its ancestors being those of the search.
    fn path(&mut self, leaf: usize, q_now_g: f32) -> Result<Vec<f32>, MparError> {
        let horizon = self.cfg.horizon;
        let m = self.cfg.deltas.len();
        let mut path = Vec::with_capacity(horizon);
        for level in 0..horizon - 1 {
            let node = leaf / self.pows[horizon - 1 - level];
            let net = &self.net;
            let d = net.d;
            let sc = self.scratch.first_mut().ok_or(MparError::Internal("no scratch"))?;
            let j = node % m;
            sc.x[..d].copy_from_slice(&self.embeds[level][j * d..(j + 1) * d]);
            let src = KeySource {
                hist: Some(&self.hist_kv),
                prev: &self.levels[..level],
                level,
                pows: &self.pows,
            };
            let mut dst: Vec<&mut [f32]> = self.path_kv.iter_mut().map(|v| &mut v[..]).collect();
            let mut y = [0f32];
            let job = RowsJob { net, src, first_node: node, rows: 1, full_last: true };
            run_rows(job, sc, &mut dst, &mut y)?;
            path.push(net.quantity_g(y[0], q_now_g));
        }
        path.push(self.leaf_g[leaf]);
        Ok(path)
    }
}
