//! The distance kernel: squared L2 between two `u8` vectors with integer arithmetic.
//!
//! Each 64-byte chunk is widened to `i16`, differenced, and its squares summed in `i32`: the pattern
//! LLVM turns into `pmaddwd` (SSE2, in every x86-64). On x86-64 with AVX2 (checked at run time) a
//! hand-written `vpmaddwd` kernel on `|a − b|` runs instead. A chunk's sum is at most
//! 64 · 255² < 2³¹; chunks accumulate into `u64`.

/// Bytes per chunk of the inner loop.
const CHUNK: usize = 64;

/// `Σ (a_i − b_i)²` over two byte slices (the shorter length is used if they differ).
pub fn squared_l2(a: &[u8], b: &[u8]) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { squared_l2_avx2(a, b) };
    }
    squared_l2_portable(a, b)
}

/// 32-byte steps: `|a − b|` in `u8` (two saturating subtractions), widened to `i16` against zero
/// and squared and pair-summed by `vpmaddwd`. The compiler's vectorisation of the portable loop
/// widens both inputs before subtracting, one more instruction per 16 bytes on a path the
/// batch-1 scan runs at memory speed.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn squared_l2_avx2(a: &[u8], b: &[u8]) -> u64 {
    use std::arch::x86_64::{
        __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_or_si256, _mm256_setzero_si256,
        _mm256_storeu_si256, _mm256_subs_epu8, _mm256_unpackhi_epi8, _mm256_unpacklo_epi8,
    };
    // A step adds at most 4 · 255² to an i32 lane, so 4,096 steps stay below 2³¹.
    const STEPS_PER_FLUSH: usize = 4096;
    let n = a.len().min(b.len());
    let (ca, ta) = a[..n].as_chunks::<32>();
    let (cb, tb) = b[..n].as_chunks::<32>();
    let zero = _mm256_setzero_si256();
    let mut total = 0u64;
    for (xa, xb) in ca.chunks(STEPS_PER_FLUSH).zip(cb.chunks(STEPS_PER_FLUSH)) {
        let mut acc = zero;
        for (x, y) in xa.iter().zip(xb) {
            // SAFETY: each is a 32-byte array; the loads are unaligned.
            let (x, y) = unsafe {
                (
                    _mm256_loadu_si256(x.as_ptr().cast::<__m256i>()),
                    _mm256_loadu_si256(y.as_ptr().cast::<__m256i>()),
                )
            };
            let d = _mm256_or_si256(_mm256_subs_epu8(x, y), _mm256_subs_epu8(y, x));
            let (lo, hi) = (_mm256_unpacklo_epi8(d, zero), _mm256_unpackhi_epi8(d, zero));
            acc = _mm256_add_epi32(acc, _mm256_madd_epi16(lo, lo));
            acc = _mm256_add_epi32(acc, _mm256_madd_epi16(hi, hi));
        }
        let mut lanes = [0u32; 8];
        // SAFETY: `lanes` is 32 bytes; the store is unaligned.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), acc) };
        total += lanes.iter().map(|&l| u64::from(l)).sum::<u64>();
    }
    let tail: u64 = ta.iter().zip(tb).map(|(&x, &y)| u64::from(x.abs_diff(y)).pow(2)).sum();
    total + tail
}

#[inline(always)]
fn squared_l2_portable(a: &[u8], b: &[u8]) -> u64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut total = 0u64;
    let (ca, ta) = a.as_chunks::<CHUNK>();
    let (cb, tb) = b.as_chunks::<CHUNK>();
    for (x, y) in ca.iter().zip(cb) {
        total += chunk(x, y) as u64;
    }
    let tail: i64 = ta
        .iter()
        .zip(tb)
        .map(|(&x, &y)| (i64::from(x) - i64::from(y)).pow(2))
        .sum();
    total + tail as u64
}

#[inline(always)]
fn chunk(x: &[u8; CHUNK], y: &[u8; CHUNK]) -> i32 {
    let mut acc = 0i32;
    for i in 0..CHUNK {
        let d = i32::from(i16::from(x[i]) - i16::from(y[i]));
        acc += d * d;
    }
    acc
}

/// The Euclidean distance, `sqrt` of [`squared_l2`].
pub fn l2(a: &[u8], b: &[u8]) -> f64 {
    (squared_l2(a, b) as f64).sqrt()
}

/// Queries per register block of [`dot_block`].
pub const BLOCK_QUERIES: usize = 4;
/// Index rows per register block of [`dot_block`].
pub const BLOCK_ROWS: usize = 2;

/// Dot products of a register block: `out[r][c] = Σ_i q[r][i] · x[c][i]` over the shortest slice.
///
/// The queries come pre-widened to `i16` (values 0–255, widened once per batch) so that each index
/// byte is widened once and multiplied by [`BLOCK_QUERIES`] queries while it sits in a register.
/// Every product is at most 255², and a lane sums two per step, so `i32` lanes hold any length
/// below 2³¹ / 65025 · 2 ≈ 66K bytes without overflow; callers pass at most a pair (6 KiB).
pub fn dot_block(q: [&[i16]; BLOCK_QUERIES], x: [&[u8]; BLOCK_ROWS]) -> [[u32; BLOCK_ROWS]; BLOCK_QUERIES] {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { dot_block_avx2(q, x) };
    }
    dot_block_portable(q, x)
}

/// The shortest length among a block's slices: the length every product runs over.
fn block_len(q: &[&[i16]; BLOCK_QUERIES], x: &[&[u8]; BLOCK_ROWS]) -> usize {
    let shortest_q = q.iter().map(|s| s.len()).min().unwrap_or(0);
    let shortest_x = x.iter().map(|s| s.len()).min().unwrap_or(0);
    shortest_q.min(shortest_x)
}

fn dot_block_portable(q: [&[i16]; BLOCK_QUERIES], x: [&[u8]; BLOCK_ROWS]) -> [[u32; BLOCK_ROWS]; BLOCK_QUERIES] {
    let n = block_len(&q, &x);
    let mut out = [[0u32; BLOCK_ROWS]; BLOCK_QUERIES];
    for (row, qr) in out.iter_mut().zip(q) {
        for (cell, xc) in row.iter_mut().zip(x) {
            let sum: i64 = qr[..n]
                .iter()
                .zip(&xc[..n])
                .map(|(&a, &b)| i64::from(a) * i64::from(b))
                .sum();
            *cell = sum as u32;
        }
    }
    out
}

/// [`dot_block`] with AVX2: `vpmovzxbw` widens 16 index bytes, `vpmaddwd` multiplies them by 16
/// query values and adds adjacent pairs into 8 `i32` lanes; 8 accumulators stay in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn dot_block_avx2(q: [&[i16]; BLOCK_QUERIES], x: [&[u8]; BLOCK_ROWS]) -> [[u32; BLOCK_ROWS]; BLOCK_QUERIES] {
    use std::arch::x86_64::*;
    const STEP: usize = 16;
    let n = block_len(&q, &x);
    let mut acc = [[_mm256_setzero_si256(); BLOCK_ROWS]; BLOCK_QUERIES];
    let mut i = 0;
    while i + STEP <= n {
        let mut xs = [_mm256_setzero_si256(); BLOCK_ROWS];
        for (v, xc) in xs.iter_mut().zip(&x) {
            // SAFETY: `i + 16 <= n <= xc.len()`, so the 16-byte unaligned load stays in bounds.
            *v = _mm256_cvtepu8_epi16(unsafe { _mm_loadu_si128(xc.as_ptr().add(i).cast()) });
        }
        for (row, qr) in acc.iter_mut().zip(&q) {
            // SAFETY: `i + 16 <= n <= qr.len()`, so the 16-lane (32-byte) unaligned load stays in bounds.
            let qv = unsafe { _mm256_loadu_si256(qr.as_ptr().add(i).cast()) };
            for (a, xv) in row.iter_mut().zip(&xs) {
                *a = _mm256_add_epi32(*a, _mm256_madd_epi16(qv, *xv));
            }
        }
        i += STEP;
    }
    let mut out = [[0u32; BLOCK_ROWS]; BLOCK_QUERIES];
    for (r, (orow, arow)) in out.iter_mut().zip(&acc).enumerate() {
        for (c, (cell, a)) in orow.iter_mut().zip(arow).enumerate() {
            let mut lanes = [0i32; 8];
            // SAFETY: `lanes` is 32 bytes, the size of one `__m256i`.
            unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast(), *a) };
            let tail: i64 = q[r][i..n]
                .iter()
                .zip(&x[c][i..n])
                .map(|(&a, &b)| i64::from(a) * i64::from(b))
                .sum();
            *cell = (lanes.iter().map(|&l| i64::from(l)).sum::<i64>() + tail) as u32;
        }
    }
    out
}

/// `Σ a_i²`, the squared norm of a byte vector.
pub fn squared_norm(a: &[u8]) -> u64 {
    const ZEROS: [u8; 1024] = [0; 1024];
    a.chunks(ZEROS.len()).map(|c| squared_l2(c, &ZEROS)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_plain_loop() {
        let a: Vec<u8> = (0..6200u32).map(|i| (i * 37 % 256) as u8).collect();
        let b: Vec<u8> = (0..6200u32).map(|i| (i * 91 % 256) as u8).collect();
        let plain: u64 = a
            .iter()
            .zip(&b)
            .map(|(&x, &y)| (i64::from(x) - i64::from(y)).pow(2) as u64)
            .sum();
        assert_eq!(squared_l2(&a, &b), plain);
        assert_eq!(squared_l2_portable(&a, &b), plain);
        assert_eq!(squared_l2(&a[..100], &b), squared_l2(&a[..100], &b[..100]));
        assert_eq!(squared_l2(&a, &a), 0);
        assert_eq!(squared_l2(&[0; 3072], &[255; 3072]), 3072 * 255 * 255);
        assert_eq!(squared_l2(&[255; 3072], &[0; 3072]), 3072 * 255 * 255);
        // Past one flush of the AVX2 accumulators (4,096 steps of 32 bytes), at the largest values.
        let long = 4096 * 32 * 2 + 7;
        assert_eq!(squared_l2(&vec![0; long], &vec![255; long]), long as u64 * 255 * 255);
        for n in [0usize, 1, 31, 32, 33, 63, 64, 65, 6144] {
            let plain: u64 = a[..n]
                .iter()
                .zip(&b[..n])
                .map(|(&x, &y)| u64::from(x.abs_diff(y)).pow(2))
                .sum();
            assert_eq!(squared_l2(&a[..n], &b[..n]), plain, "length {n}");
        }
    }

    #[test]
    fn dot_block_matches_a_plain_loop_with_tails_and_extremes() {
        let bytes = |seed: u32, n: usize| -> Vec<u8> { (0..n as u32).map(|i| (i * seed % 256) as u8).collect() };
        let plain = |q: &[i16], x: &[u8]| -> u32 {
            q.iter().zip(x).map(|(&a, &b)| i64::from(a) * i64::from(b)).sum::<i64>() as u32
        };
        for n in [0usize, 1, 15, 16, 17, 512, 3072, 3083, 6144] {
            let q: Vec<Vec<i16>> = (0..BLOCK_QUERIES as u32)
                .map(|r| bytes(37 + 2 * r, n).into_iter().map(i16::from).collect())
                .collect();
            let x: Vec<Vec<u8>> = (0..BLOCK_ROWS as u32).map(|c| bytes(91 + 4 * c, n)).collect();
            let qs: [&[i16]; BLOCK_QUERIES] = std::array::from_fn(|r| q[r].as_slice());
            let xs: [&[u8]; BLOCK_ROWS] = std::array::from_fn(|c| x[c].as_slice());
            let want: [[u32; BLOCK_ROWS]; BLOCK_QUERIES] =
                std::array::from_fn(|r| std::array::from_fn(|c| plain(qs[r], xs[c])));
            assert_eq!(dot_block(qs, xs), want, "n = {n}");
            assert_eq!(dot_block_portable(qs, xs), want, "n = {n}");
        }
        let full_q = vec![255i16; 6144];
        let full_x = vec![255u8; 6144];
        let top = dot_block([&full_q; BLOCK_QUERIES], [&full_x; BLOCK_ROWS]);
        assert!(top.iter().flatten().all(|&d| d == 6144 * 255 * 255));
        let short = dot_block([&full_q[..20]; BLOCK_QUERIES], [&full_x[..100]; BLOCK_ROWS]);
        assert!(short.iter().flatten().all(|&d| d == 20 * 255 * 255));
        let norm_input = bytes(53, 3100);
        assert_eq!(squared_norm(&norm_input), squared_l2(&norm_input, &vec![0; 3100]));
    }
}
