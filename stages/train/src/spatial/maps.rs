//! Channels-last feature maps (`[image][y][x][channel]`) and the moves between the encoder and
//! decoder layers: joining two maps' channels, splitting them again, nearest-neighbour upsampling
//! by two and its adjoint, and reading or adding one pixel's channels. Each backward move is the
//! exact adjoint of its forward move (tested), so that gradients flow through them unchanged.

/// The channels of `a` then `b` at every pixel: `pixels` pixels of `ca` and `cb` channels each.
pub fn concat(a: &[f32], ca: usize, b: &[f32], cb: usize, pixels: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(pixels * (ca + cb));
    for (pa, pb) in a.chunks_exact(ca).zip(b.chunks_exact(cb)).take(pixels) {
        out.extend_from_slice(pa);
        out.extend_from_slice(pb);
    }
    out
}

/// The inverse of [`concat`]: the first `ca` and the other `cb` channels of every pixel.
pub fn split(x: &[f32], ca: usize, cb: usize) -> (Vec<f32>, Vec<f32>) {
    let pixels = x.len() / (ca + cb);
    let (mut a, mut b) = (Vec::with_capacity(pixels * ca), Vec::with_capacity(pixels * cb));
    for p in x.chunks_exact(ca + cb) {
        a.extend_from_slice(&p[..ca]);
        b.extend_from_slice(&p[ca..]);
    }
    (a, b)
}

/// Each pixel of `images` maps of `side × side × channels` repeated over a 2×2 block.
pub fn upsample2(x: &[f32], images: usize, side: usize, channels: usize) -> Vec<f32> {
    let big = 2 * side;
    let mut out = vec![0.0f32; images * big * big * channels];
    for (dst, src) in out
        .chunks_exact_mut(big * big * channels)
        .zip(x.chunks_exact(side * side * channels))
    {
        for y in 0..big {
            for x in 0..big {
                let from = ((y / 2) * side + x / 2) * channels;
                dst[(y * big + x) * channels..][..channels].copy_from_slice(&src[from..][..channels]);
            }
        }
    }
    out
}

/// The adjoint of [`upsample2`]: each 2×2 block's gradients summed into the pixel it came from.
/// `side` is the small map's side.
pub fn upsample2_adjoint(grad: &[f32], images: usize, side: usize, channels: usize) -> Vec<f32> {
    let big = 2 * side;
    let mut out = vec![0.0f32; images * side * side * channels];
    for (dst, src) in out
        .chunks_exact_mut(side * side * channels)
        .zip(grad.chunks_exact(big * big * channels))
    {
        for y in 0..big {
            for x in 0..big {
                let to = ((y / 2) * side + x / 2) * channels;
                for (d, s) in dst[to..][..channels]
                    .iter_mut()
                    .zip(&src[(y * big + x) * channels..][..channels])
                {
                    *d += s;
                }
            }
        }
    }
    out
}

/// The channels of pixel `(x, y)` of image `image` in maps of `side × side × channels`.
pub fn pixel(x_map: &[f32], image: usize, side: usize, channels: usize, (x, y): (usize, usize)) -> &[f32] {
    &x_map[((image * side + y) * side + x) * channels..][..channels]
}

/// Adds `values` to the channels of pixel `(x, y)` of image `image`: the adjoint of [`pixel`].
pub fn add_at_pixel(
    x_map: &mut [f32],
    image: usize,
    side: usize,
    channels: usize,
    (x, y): (usize, usize),
    values: &[f32],
) {
    let at = ((image * side + y) * side + x) * channels;
    for (d, v) in x_map[at..][..channels].iter_mut().zip(values) {
        *d += v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(x, y)| f64::from(*x) * f64::from(*y)).sum()
    }

    fn ramp(n: usize, k: f32) -> Vec<f32> {
        (0..n).map(|i| ((i as f32 * k).sin() * 3.0).round() / 2.0).collect()
    }

    #[test]
    fn upsampling_and_its_adjoint_agree_on_every_inner_product() {
        let (images, side, ch) = (2, 3, 4);
        let x = ramp(images * side * side * ch, 0.7);
        let g = ramp(images * 4 * side * side * ch, 1.3);
        let lhs = dot(&upsample2(&x, images, side, ch), &g);
        let rhs = dot(&x, &upsample2_adjoint(&g, images, side, ch));
        assert!((lhs - rhs).abs() < 1e-9, "{lhs} vs {rhs}");
    }

    #[test]
    fn split_undoes_concat() {
        let (a, b) = (ramp(5 * 2, 0.3), ramp(5 * 3, 0.9));
        let joined = concat(&a, 2, &b, 3, 5);
        assert_eq!(joined.len(), 25);
        assert_eq!(split(&joined, 2, 3), (a, b));
    }

    #[test]
    fn a_pixel_is_read_where_it_is_added() {
        let mut map = vec![0.0f32; 2 * 4 * 4 * 3];
        add_at_pixel(&mut map, 1, 4, 3, (2, 1), &[1.0, 2.0, 3.0]);
        assert_eq!(pixel(&map, 1, 4, 3, (2, 1)), &[1.0, 2.0, 3.0]);
        assert_eq!(map.iter().sum::<f32>(), 6.0);
        assert_eq!(map[((4 + 1) * 4 + 2) * 3], 1.0);
    }
}
