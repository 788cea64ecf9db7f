//! The Riccati step's dense products `c (+)= aᵀ b`: register tiles with AVX2 + FMA where the CPU has them
//! (detected at run time on x86_64), row updates everywhere else.
//!
//! Why tiles: the row-update form (`c[i][..] += a[l][i] · b[l][..]`, one row of `c` loaded and stored per
//! multiply-add) is bound by loads and stores at about one multiply-add per cycle whatever the vector
//! width, which is why builds for AVX2 ran no faster than for SSE2. A tile of `c` (up to 4 rows × 12
//! columns) stays in registers for the whole sum over `l`, so each `l` costs the tile's multiply-adds
//! against three loads of `b`'s row segment and one broadcast per row of `a`. A step `l` whose `a` entries
//! are all zero for the tile's rows is skipped, which keeps most of the advantage the row updates take from
//! the zeros of the forward-Euler `B'` (position and attitude rows) and `A'`.
//!
//! Why row updates on the portable path: without wide registers a tile gains little, and the row updates
//! skip every single zero of `a`; on the Riccati's operands they are the faster portable form (portable
//! 4 × 4 tiles made a whole solve 25 % slower here). They are also the Cortex-M firmware's arithmetic.
//!
//! The paths sum in different orders and the AVX2 one fuses each multiply-add: they agree to rounding
//! (tested to 1e-12 relative), and each is deterministic. A host that needs the firmware's arithmetic bit
//! for bit asks for [`Simd::Portable`] through the solver's options.

use super::flops;
use core::sync::atomic::{AtomicU8, Ordering};

/// Which implementation of the products runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Simd {
    /// Plain Rust on every target, the Cortex-M firmware's arithmetic.
    Portable,
    /// AVX2 and FMA intrinsics; only ever chosen where the CPU has both ([`Simd::detect`]).
    Avx2Fma,
}

/// The detected path: 0 not yet detected, else `1 + Simd as u8`.
static DETECTED: AtomicU8 = AtomicU8::new(0);

impl Simd {
    /// The fastest path this CPU runs, detected once (CPUID on x86_64; portable elsewhere).
    pub fn detect() -> Simd {
        match DETECTED.load(Ordering::Relaxed) {
            1 => Simd::Portable,
            2 => Simd::Avx2Fma,
            _ => {
                let p = if cpu_has_avx2_fma() {
                    Simd::Avx2Fma
                } else {
                    Simd::Portable
                };
                DETECTED.store(1 + p as u8, Ordering::Relaxed);
                p
            }
        }
    }

    /// `self` where this CPU can run it, else the portable path (a request for AVX2 on a CPU without it
    /// must not execute illegal instructions).
    fn runnable(self) -> Simd {
        match self {
            Simd::Avx2Fma if Simd::detect() == Simd::Avx2Fma => Simd::Avx2Fma,
            _ => Simd::Portable,
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn cpu_has_avx2_fma() -> bool {
    use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
    // CPUID exists on every x86_64 CPU; leaf 7 is read only where leaf 0 says it exists.
    let max_leaf = __cpuid(0).eax;
    let l1 = __cpuid(1);
    let (fma, osxsave, avx) = (l1.ecx >> 12 & 1, l1.ecx >> 27 & 1, l1.ecx >> 28 & 1);
    if max_leaf < 7 || fma == 0 || osxsave == 0 || avx == 0 {
        return false;
    }
    let avx2 = __cpuid_count(7, 0).ebx >> 5 & 1;
    // SAFETY: OSXSAVE is set, so XGETBV is available; the OS must save the YMM state (XCR0 bits 1, 2).
    let xcr0 = unsafe { _xgetbv(0) };
    avx2 == 1 && xcr0 & 6 == 6
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx2_fma() -> bool {
    false
}

/// Which part of `c` a product writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// All of the leading `m × n` block.
    Full,
    /// The upper triangle `j ≥ i` of the leading `n × n` block (for symmetric results).
    Upper,
}

/// Rows of a tile.
#[cfg(target_arch = "x86_64")]
const TR: usize = 4;
/// Columns of one AVX2 vector.
#[cfg(target_arch = "x86_64")]
const TC: usize = 4;

/// `c (+)= aᵀ b` on the leading blocks: `c[i][j] (+)= Σ_{l<k} a[l][i] b[l][j]` for `i < m`, `j < n`
/// ([`Part::Full`]), or only `j ≥ i` of the `n × n` block ([`Part::Upper`], `m` must equal `n`; entries below
/// the diagonal are left as they are). With `acc` false the written part is overwritten.
#[allow(clippy::too_many_arguments)]
#[allow(unsafe_code)]
pub fn mul_tn<const CA: usize, const CB: usize, const CC: usize>(
    simd: Simd,
    part: Part,
    m: usize,
    n: usize,
    k: usize,
    a: &[[f64; CA]],
    b: &[[f64; CB]],
    c: &mut [[f64; CC]],
    acc: bool,
) {
    // Every access below stays inside these: the tiles read a[..k][..m], b[..k][..n], write c[..m][..n].
    assert!(m <= CA && n <= CB && n <= CC && (part == Part::Full || m == n));
    let (a, b, c) = (&a[..k], &b[..k], &mut c[..m]);
    if !acc {
        for (i, row) in c.iter_mut().enumerate() {
            let from = if part == Part::Upper { i } else { 0 };
            row[from..n].fill(0.0);
        }
    }
    // Columns from `n4` on (fewer than a vector's width) go to the row updates on either path.
    let n4 = match simd.runnable() {
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => {
            let n4 = n - n % TC;
            let mut i0 = 0;
            while i0 < m {
                let rows = TR.min(m - i0);
                // Upper: the tiles of row block i0 start at the diagonal; the first one stores only j ≥ i.
                let mut j0 = if part == Part::Upper { i0 } else { 0 };
                let mut first = part == Part::Upper;
                while j0 < n4 {
                    let t = Tile {
                        i0,
                        j0,
                        rows,
                        cols: n4 - j0,
                        skip_below: first,
                    };
                    // SAFETY: the path is runnable (the CPU has AVX2 and FMA), the tile has at least 4
                    // columns and lies inside the blocks asserted above.
                    j0 += unsafe { avx2::tile(&t, a, b, c) };
                    first = false;
                }
                i0 += rows;
            }
            n4
        }
        _ => 0,
    };
    row_updates(part, m, n4, n, a, b, c);
}

/// Columns `j_lo..n` of the product by row updates, `c[i][j] += a[l][i] · b[l][j]` for each `l`, `i`,
/// skipping every zero `a[l][i]`: the portable path (on operands with the forward-Euler zeros of `B'` and
/// `A'` this beats portable tiles, which can only skip a step when a whole tile row of `a` is zero), and
/// the AVX2 path's last columns.
fn row_updates<const CA: usize, const CB: usize, const CC: usize>(
    part: Part,
    m: usize,
    j_lo: usize,
    n: usize,
    a: &[[f64; CA]],
    b: &[[f64; CB]],
    c: &mut [[f64; CC]],
) {
    for (al, bl) in a.iter().zip(b) {
        for (i, (ci, &ali)) in c.iter_mut().zip(&al[..m]).enumerate() {
            let from = if part == Part::Upper { j_lo.max(i) } else { j_lo };
            if ali != 0.0 && from < n {
                flops::add(2 * (n - from));
                for (cij, blj) in ci[from..n].iter_mut().zip(&bl[from..n]) {
                    *cij += ali * blj;
                }
            }
        }
    }
}

/// One tile of `c`: rows `i0..i0 + rows`, columns from `j0` (`cols` of them remain before the row-update
/// columns); with `skip_below`, entries under the diagonal are not written.
#[cfg(target_arch = "x86_64")]
struct Tile {
    i0: usize,
    j0: usize,
    rows: usize,
    cols: usize,
    skip_below: bool,
}

#[cfg(target_arch = "x86_64")]
impl Tile {
    /// Adds `sum` (rows × `width` columns, row-major with `stride`) into `c`.
    #[inline(always)]
    fn store<const CC: usize>(&self, sum: &[f64], stride: usize, width: usize, c: &mut [[f64; CC]]) {
        for r in 0..self.rows {
            let row = &mut c[self.i0 + r][self.j0..self.j0 + width];
            let sum = &sum[r * stride..r * stride + width];
            // Under the diagonal: the columns before row i0 + r.
            let from = if self.skip_below {
                (self.i0 + r).saturating_sub(self.j0).min(width)
            } else {
                0
            };
            for (e, s) in row[from..].iter_mut().zip(&sum[from..]) {
                *e += s;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx2 {
    use super::{Tile, TC, TR};
    use core::arch::x86_64::{
        __m256d, _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };

    /// Vectors of 4 across the widest tile: 12 accumulators, three loads of `b` and a broadcast fill
    /// the 16 YMM registers (and 36 and 24 columns split into whole tiles).
    const TV: usize = 3;

    /// One tile of up to 4 rows × 12 columns (8 or 4 where fewer remain): returns the columns
    /// done.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; `t.cols ≥ 4` and the tile's rows and columns inside `a`, `b`, `c`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn tile<const CA: usize, const CB: usize, const CC: usize>(
        t: &Tile,
        a: &[[f64; CA]],
        b: &[[f64; CB]],
        c: &mut [[f64; CC]],
    ) -> usize {
        match (t.rows, t.cols / TC) {
            (4, 3..) => wide::<4, 3, CA, CB, CC>(t, a, b, c),
            (3, 3..) => wide::<3, 3, CA, CB, CC>(t, a, b, c),
            (2, 3..) => wide::<2, 3, CA, CB, CC>(t, a, b, c),
            (1, 3..) => wide::<1, 3, CA, CB, CC>(t, a, b, c),
            (4, 2) => wide::<4, 2, CA, CB, CC>(t, a, b, c),
            (3, 2) => wide::<3, 2, CA, CB, CC>(t, a, b, c),
            (2, 2) => wide::<2, 2, CA, CB, CC>(t, a, b, c),
            (1, 2) => wide::<1, 2, CA, CB, CC>(t, a, b, c),
            (4, _) => wide::<4, 1, CA, CB, CC>(t, a, b, c),
            (3, _) => wide::<3, 1, CA, CB, CC>(t, a, b, c),
            (2, _) => wide::<2, 1, CA, CB, CC>(t, a, b, c),
            _ => wide::<1, 1, CA, CB, CC>(t, a, b, c),
        }
    }

    /// `R` rows × `V` vectors of accumulators, summed over every `l` whose `a` entries are not all zero.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn wide<const R: usize, const V: usize, const CA: usize, const CB: usize, const CC: usize>(
        t: &Tile,
        a: &[[f64; CA]],
        b: &[[f64; CB]],
        c: &mut [[f64; CC]],
    ) -> usize {
        let mut acc: [[__m256d; V]; R] = [[_mm256_setzero_pd(); V]; R];
        // Counted only with the feature: a loop-carried counter, even one optimized away at the end,
        // changes how this loop is compiled (about 50 % more instructions in the tiles, measured).
        #[cfg(feature = "flops")]
        let mut steps = 0;
        for (al, bl) in a.iter().zip(b) {
            let ar = &al[t.i0..t.i0 + R];
            let av: [f64; R] = core::array::from_fn(|r| ar[r]);
            if av.iter().all(|x| *x == 0.0) {
                continue;
            }
            #[cfg(feature = "flops")]
            {
                steps += 1;
            }
            let bl = &bl[t.j0..t.j0 + V * TC];
            // SAFETY: `bl` holds V·4 values (sliced above).
            let bv: [__m256d; V] =
                core::array::from_fn(|v| unsafe { _mm256_loadu_pd(bl.as_ptr().add(v * TC)) });
            for r in 0..R {
                let s = _mm256_set1_pd(av[r]);
                for v in 0..V {
                    acc[r][v] = _mm256_fmadd_pd(s, bv[v], acc[r][v]);
                }
            }
        }
        let mut sum = [[0.0; TV * TC]; TR];
        for r in 0..R {
            for v in 0..V {
                // SAFETY: row r of `sum` holds TV·4 ≥ V·4 values.
                unsafe { _mm256_storeu_pd(sum[r].as_mut_ptr().add(v * TC), acc[r][v]) };
            }
        }
        // The multiply-adds and the stores' additions.
        #[cfg(feature = "flops")]
        super::flops::add(steps * 2 * R * V * TC + R * V * TC);
        t.store(sum.as_flattened(), TV * TC, V * TC, c);
        V * TC
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// A 36-column block with some zero rows and zero runs, as `B'` and `A'` have.
    fn block(seed: &mut u64) -> [[f64; 36]; 36] {
        core::array::from_fn(|l| {
            core::array::from_fn(|j| {
                if l % 5 == 2 || (l % 3 == 0 && j % 7 < 3) {
                    0.0
                } else {
                    lcg(seed)
                }
            })
        })
    }

    /// The sum in the textbook order.
    fn reference(
        part: Part,
        m: usize,
        n: usize,
        k: usize,
        a: &[[f64; 36]],
        b: &[[f64; 36]],
        c: &mut [[f64; 36]],
    ) {
        for i in 0..m {
            for j in 0..n {
                if part == Part::Upper && j < i {
                    continue;
                }
                c[i][j] += (0..k).map(|l| a[l][i] * b[l][j]).sum::<f64>();
            }
        }
    }

    /// Both paths (where the CPU runs AVX2 + FMA) against the textbook sum, at every size the NMPC uses
    /// and at odd ones, accumulating and not, full and upper; entries outside the written part untouched.
    #[test]
    fn paths_agree_with_the_textbook_product() {
        let mut seed = 7;
        let (a, b) = (block(&mut seed), block(&mut seed));
        let c0 = block(&mut seed);
        let paths = [Simd::Portable, Simd::detect()];
        for (m, n, k) in [
            (36, 36, 36),
            (24, 36, 36),
            (12, 36, 36),
            (24, 24, 10),
            (9, 36, 10),
            (36, 36, 10),
            (7, 13, 5),
            (1, 1, 1),
            (3, 5, 0),
        ] {
            for part in [Part::Full, Part::Upper] {
                let (m, n) = if part == Part::Upper { (n, n) } else { (m, n) };
                for acc in [true, false] {
                    let mut want = c0;
                    if !acc {
                        for i in 0..m {
                            for j in 0..n {
                                if part == Part::Full || j >= i {
                                    want[i][j] = 0.0;
                                }
                            }
                        }
                    }
                    reference(part, m, n, k, &a, &b, &mut want);
                    for path in paths {
                        let mut got = c0;
                        mul_tn(path, part, m, n, k, &a, &b, &mut got, acc);
                        for i in 0..36 {
                            for j in 0..36 {
                                let tol = 1e-12 * (1.0 + want[i][j].abs());
                                assert!(
                                    (got[i][j] - want[i][j]).abs() <= tol,
                                    "{path:?} {part:?} {m}x{n}x{k} acc {acc}: c[{i}][{j}] {} vs {}",
                                    got[i][j],
                                    want[i][j]
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The counted operations of a product are what it executes: a dense `aᵀ b` costs `2 m n k` for the
    /// multiply-adds, and the AVX2 tiles `m n` more for adding their sums into `c`; zero rows of `a` are not
    /// counted. The only test run with the feature (`cargo test -p tandem-core --features flops --lib
    /// flops`): the count is global, so nothing may run beside it.
    #[cfg(feature = "flops")]
    #[test]
    fn flops_are_counted_as_executed() {
        let mut seed = 3;
        let a: [[f64; 36]; 36] = core::array::from_fn(|_| core::array::from_fn(|_| lcg(&mut seed)));
        let mut c = [[0.0; 36]; 36];
        let dense = 2 * 36 * 36 * 36;
        crate::math::flops::take();
        mul_tn(Simd::Portable, Part::Full, 36, 36, 36, &a, &a, &mut c, false);
        assert_eq!(crate::math::flops::take(), Some(dense));
        let mut sparse = a;
        for row in sparse.iter_mut().step_by(2) {
            *row = [0.0; 36];
        }
        mul_tn(Simd::Portable, Part::Full, 36, 36, 36, &sparse, &a, &mut c, false);
        assert_eq!(crate::math::flops::take(), Some(dense / 2));
        if Simd::detect() == Simd::Avx2Fma {
            mul_tn(Simd::Avx2Fma, Part::Full, 36, 36, 36, &a, &a, &mut c, false);
            assert_eq!(crate::math::flops::take(), Some(dense + 36 * 36));
        }
    }

    #[test]
    fn detection_is_stable_and_runnable() {
        let p = Simd::detect();
        assert_eq!(p, Simd::detect());
        assert_eq!(Simd::Portable.runnable(), Simd::Portable);
        assert_eq!(Simd::Avx2Fma.runnable(), p);
    }
}
