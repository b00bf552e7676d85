//! The transformation systems on AVX2, written with its intrinsics: the state of 5 to 12
//! DOFs in V = 2 or 3 registers per quantity, and the recorded samples written as runs of 4
//! values of each DOF's column through 4 × 4 transposes of a tile of 4 steps, each store
//! prefetching its column's next line. Every arithmetic operation is the one
//! [`Transform::run`] performs, in the same order and without fused multiply-adds, so the
//! results are the same bits (tested).

use super::{EulerStep, Recorder, Transform};
use std::arch::x86_64::*;
use std::mem::MaybeUninit;

/// Steps of recorded samples held before they are written out.
const TILE: usize = 4;

/// How far ahead of each store, in samples, the destination column's line is prefetched.
/// The chunk writes up to 36 columns side by side, a few values each per tile, more
/// streams than the CPU's own prefetcher follows; without the hint each new line is a
/// demand miss while the stores wait (measured in docs/benchmarks.md).
const AHEAD: usize = 16;

/// The widest chunk: three vectors of four lanes.
const WIDEST: usize = 12;

/// `$body` once for each of the chunk's `V` vectors, with `$j` a constant index: every
/// index into the per-vector arrays is then a constant, so the arrays live in registers
/// (a loop over them would keep them in memory and send each step through it).
macro_rules! per_vector {
    ($v:expr, |$j:ident| $body:block) => {{
        {
            const $j: usize = 0;
            $body
        }
        if $v > 1 {
            const $j: usize = 1;
            $body
        }
        if $v > 2 {
            const $j: usize = 2;
            $body
        }
    }};
}

/// The DOF counts the kernel runs: those that fill at least two of its vectors and fit in
/// three. Fewer DOFs and more run the lane loop's AVX2 build, which is faster there
/// (measured in docs/benchmarks.md), with the same bits.
pub(super) const DOFS: std::ops::RangeInclusive<usize> = 5..=WIDEST;

/// Runs `job` into `out`: its DOFs (a count in [`DOFS`]) in one chunk of two or three
/// vectors.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn run<const PLAIN: bool>(job: &Transform<'_>, out: &mut Recorder) {
    let dof = job.start.len();
    debug_assert!(DOFS.contains(&dof));
    // SAFETY: the caller guarantees AVX2.
    unsafe {
        if dof <= 8 {
            chunk::<2, PLAIN>(job, dof, out)
        } else {
            chunk::<3, PLAIN>(job, dof, out)
        }
    }
}

/// Writes a full tile of one quantity to DOFs `0 .. lanes`, samples `row ..
/// row + 4`, of the column-major table `buf` (`rows` samples a DOF): each block of 4 lanes
/// by a 4 × 4 transpose (8 shuffles) and one 4-value store per DOF.
#[target_feature(enable = "avx2")]
#[inline]
fn flush_full<const V: usize>(
    tile: &[[f64; WIDEST]; TILE],
    lanes: usize,
    row: usize,
    rows: usize,
    buf: &mut [MaybeUninit<f64>],
) {
    // One bounds check for the whole block: every store below lands in
    // `buf[row .. (lanes - 1) * rows + row + 4]`.
    assert!(row + TILE <= rows && lanes * rows <= buf.len() && (1..=4 * V).contains(&lanes));
    // SAFETY: within `buf` (checked above) for every offset (4J + l) * rows, 4J + l < lanes.
    let base = unsafe { buf.as_mut_ptr().cast::<f64>().add(row) };
    per_vector!(V, |J| {
        // SAFETY: each load reads 4 values of a row of 12 (4J + 4 ≤ 12).
        let r: [__m256d; TILE] =
            std::array::from_fn(|t| unsafe { _mm256_loadu_pd(tile[t][4 * J..4 * J + 4].as_ptr()) });
        let (t0, t1) = (
            _mm256_unpacklo_pd(r[0], r[1]),
            _mm256_unpackhi_pd(r[0], r[1]),
        );
        let (t2, t3) = (
            _mm256_unpacklo_pd(r[2], r[3]),
            _mm256_unpackhi_pd(r[2], r[3]),
        );
        // cols[l][t] = tile[t][4J + l].
        let cols = [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ];
        for (l, col) in cols.iter().enumerate() {
            if 4 * J + l < lanes {
                let at = (4 * J + l) * rows;
                // SAFETY: see `base`; 4 values from offset (4J + l) * rows.
                unsafe { _mm256_storeu_pd(base.add(at), *col) };
                // A hint, never a fault: any address may be prefetched.
                _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(at + AHEAD).cast::<i8>());
            }
        }
    });
}

/// Writes the first `filled` rows of one quantity's tile to DOFs `0 .. lanes`,
/// samples `row ..`, value by value (the run's last, partial tile).
fn flush_partial(
    tile: &[[f64; WIDEST]; TILE],
    filled: usize,
    lanes: usize,
    row: usize,
    rows: usize,
    buf: &mut [MaybeUninit<f64>],
) {
    for l in 0..lanes {
        let start = l * rows + row;
        for (dst, src) in buf[start..start + filled].iter_mut().zip(tile) {
            *dst = MaybeUninit::new(src[l]);
        }
    }
}

/// The `lanes` DOFs of `job` (all of them) through every step, into `out`.
///
/// # Safety
/// The CPU must have AVX2.
#[target_feature(enable = "avx2")]
unsafe fn chunk<const V: usize, const PLAIN: bool>(
    job: &Transform<'_>,
    lanes: usize,
    out: &mut Recorder,
) {
    let Transform {
        gs,
        nus,
        nu_dots,
        k,
        every,
        first_due,
        inv_tau,
        dt,
        alpha_z,
        beta_z,
        ..
    } = *job;
    let steps = gs.len() / k;
    let width = 4 * V;
    let (y_init, goals, w_t) = job.padded_chunk(0, lanes, width);
    // SAFETY (every load below): it reads 4 values within the slice it names (checked by
    // slicing); the CPU has AVX2 (this function's contract).
    let load = |v: &[f64], j: usize| unsafe { _mm256_loadu_pd(v[4 * j..4 * j + 4].as_ptr()) };
    let zero = _mm256_setzero_pd();
    let (mut y, mut g, mut z) = ([zero; V], [zero; V], [zero; V]);
    per_vector!(V, |J| {
        y[J] = load(&y_init, J);
        g[J] = load(&goals, J);
    });
    let (az, bz) = (_mm256_set1_pd(alpha_z), _mm256_set1_pd(beta_z));
    let inv = _mm256_set1_pd(inv_tau);
    let plain = EulerStep::new(inv_tau, dt, alpha_z, beta_z);
    let plain_ky = _mm256_set1_pd(plain.k_y);
    let mut plain_kyg = [zero; V];
    per_vector!(V, |J| {
        plain_kyg[J] = _mm256_mul_pd(plain_ky, g[J]);
    });
    let mut tile = [[[0.0f64; WIDEST]; TILE]; 3];
    let (mut filled, mut row) = (0usize, 0usize);
    let mut due = first_due;
    let rows = out.rows;
    let w_rows = &w_t[..k * width];
    for n in 0..steps {
        let (nu, nu_dot) = if PLAIN {
            (1.0, 0.0)
        } else {
            (nus[n], nu_dots[n])
        };
        let c = nu * inv_tau;
        let g_n = &gs[n * k..(n + 1) * k];
        let mut f = [zero; V];
        for (w, gi) in w_rows.chunks_exact(width).zip(g_n) {
            let gi = _mm256_set1_pd(*gi);
            per_vector!(V, |J| {
                f[J] = _mm256_add_pd(f[J], _mm256_mul_pd(load(w, J), gi));
            });
        }
        if n == due {
            due += every;
            let (cv, nuv, nudv) = (
                _mm256_set1_pd(c),
                _mm256_set1_pd(nu),
                _mm256_set1_pd(nu_dot),
            );
            per_vector!(V, |J| {
                // zd = c (α_z (β_z (g − y) − z) + f); ẏ = c z; ÿ = (ν zd + ν̇ z)/τ, and
                // ÿ = ż/τ at ν ≡ 1 (as in the portable path).
                let e = _mm256_sub_pd(_mm256_mul_pd(bz, _mm256_sub_pd(g[J], y[J])), z[J]);
                let zd = _mm256_mul_pd(cv, _mm256_add_pd(_mm256_mul_pd(az, e), f[J]));
                let yd = _mm256_mul_pd(cv, z[J]);
                let ydd = if PLAIN {
                    _mm256_mul_pd(zd, inv)
                } else {
                    _mm256_mul_pd(
                        _mm256_add_pd(_mm256_mul_pd(nuv, zd), _mm256_mul_pd(nudv, z[J])),
                        inv,
                    )
                };
                let mut at = |q: usize| tile[q][filled][4 * J..4 * J + 4].as_mut_ptr();
                // SAFETY: each store writes 4 values of a tile row of 12 (4J + 4 ≤ 12).
                unsafe {
                    _mm256_storeu_pd(at(0), y[J]);
                    _mm256_storeu_pd(at(1), yd);
                    _mm256_storeu_pd(at(2), ydd);
                }
            });
            filled += 1;
            if filled == TILE {
                for (q, buf) in [&mut out.pos, &mut out.vel, &mut out.acc]
                    .into_iter()
                    .enumerate()
                {
                    flush_full::<V>(&tile[q], lanes, row, rows, buf);
                }
                row += TILE;
                filled = 0;
            }
        }
        if n + 1 == steps {
            break;
        }
        let euler = if PLAIN {
            plain
        } else {
            EulerStep::new(c, dt, alpha_z, beta_z)
        };
        let (a, b, k_y) = (
            _mm256_set1_pd(euler.a),
            _mm256_set1_pd(euler.b),
            _mm256_set1_pd(euler.k_y),
        );
        // drive = k_y g + b f; z' = a z − k_y y + drive; y' = y + b z. At ν ≡ 1, k_y g is
        // the same product every step, formed once.
        per_vector!(V, |J| {
            let kyg = if PLAIN {
                plain_kyg[J]
            } else {
                _mm256_mul_pd(k_y, g[J])
            };
            let drive = _mm256_add_pd(kyg, _mm256_mul_pd(b, f[J]));
            let z_old = z[J];
            z[J] = _mm256_add_pd(
                _mm256_sub_pd(_mm256_mul_pd(a, z_old), _mm256_mul_pd(k_y, y[J])),
                drive,
            );
            y[J] = _mm256_add_pd(y[J], _mm256_mul_pd(b, z_old));
        });
    }
    if filled > 0 {
        for (q, buf) in [&mut out.pos, &mut out.vel, &mut out.acc]
            .into_iter()
            .enumerate()
        {
            flush_partial(&tile[q], filled, lanes, row, rows, buf);
        }
    }
    out.chunk_done(lanes, row + filled);
}
