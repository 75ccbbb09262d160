//! Pixels to tensors: the one conversion that training and inference share, so both see the same
//! numbers for the same image.

use burn::tensor::{Device, Int, Tensor, TensorData};

/// `rgb8` images of `side × side`, row-major (HWC), → `[n, 3, side, side]` in [-0.5, 0.5].
pub fn images_to_tensor<'a>(
    images: impl ExactSizeIterator<Item = &'a [u8]>,
    side: usize,
    device: &Device,
) -> Tensor<4> {
    let n = images.len();
    let plane = side * side;
    let mut out = vec![0f32; n * 3 * plane];
    for (i, img) in images.enumerate() {
        debug_assert_eq!(img.len(), plane * 3);
        let base = i * 3 * plane;
        for (p, px) in img.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[base + c * plane + p] = f32::from(px[c]) / 255.0 - 0.5;
            }
        }
    }
    Tensor::from_data(TensorData::new(out, [n, 3, side, side]), device)
}

/// Class indices → an `Int` tensor `[n]`.
pub fn labels_to_tensor(labels: impl ExactSizeIterator<Item = u32>, device: &Device) -> Tensor<1, Int> {
    let v: Vec<i64> = labels.map(i64::from).collect();
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

/// A `[n, k]` float tensor's values, row-major.
pub fn to_rows(t: Tensor<2>) -> (usize, usize, Vec<f32>) {
    let [n, k] = t.dims();
    let v = t.into_data().convert::<f32>().try_into_vec::<f32>().unwrap_or_default();
    (n, k, v)
}
