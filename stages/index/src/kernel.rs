//! The distance kernel: squared L2 between two `u8` vectors with integer arithmetic.
//!
//! Each 64-byte chunk is widened to `i16`, differenced, and its squares summed in `i32`: the pattern
//! LLVM turns into `pmaddwd` (SSE2, in every x86-64) or `vpmaddwd` (AVX2). On x86-64 an AVX2 copy of
//! the same safe code is chosen at run time when the CPU has it. A chunk's sum is at most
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

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn squared_l2_avx2(a: &[u8], b: &[u8]) -> u64 {
    squared_l2_portable(a, b)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_plain_loop() {
        let a: Vec<u8> = (0..3100u32).map(|i| (i * 37 % 256) as u8).collect();
        let b: Vec<u8> = (0..3100u32).map(|i| (i * 91 % 256) as u8).collect();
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
    }
}
