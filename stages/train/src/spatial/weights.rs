//! The spatial model on disk: its weights as safetensors (named tensors, the configuration in the
//! file's metadata), and a training checkpoint (the weights and Adam's moments in one safetensors
//! file, Adam's step in its metadata).

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::params::Adam;
use super::{SpatialConfig, SpatialError, SpatialNet, SpatialParams};

/// A weights or checkpoint file larger than this is refused before it is read: the standard
/// model's weights and two moments are about 3 MB, the widest sensible ones a few hundred.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

const CONFIG_KEY: &str = "spatial_config";
const ADAM_STEP_KEY: &str = "adam_step";

fn io(path: &Path, e: impl std::fmt::Display) -> SpatialError {
    SpatialError::File {
        path: path.to_path_buf(),
        problem: e.to_string(),
    }
}

fn le_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The named tensors of `params` under `prefix`, as little-endian f32 bytes.
fn tensors(params: &SpatialParams, prefix: &str) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    params
        .named()
        .into_iter()
        .map(|(name, shape, values)| (format!("{prefix}{name}"), shape, le_bytes(values)))
        .collect()
}

fn write(
    path: &Path,
    tensors: &[(String, Vec<usize>, Vec<u8>)],
    meta: HashMap<String, String>,
) -> Result<(), SpatialError> {
    let views = tensors
        .iter()
        .map(|(name, shape, bytes)| Ok((name.clone(), TensorView::new(Dtype::F32, shape.clone(), bytes)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(|e| io(path, e))?;
    let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| io(path, e))?;
    ropeline_store::fsutil::write_atomic(path, &bytes).map_err(|e| io(path, e))
}

fn read_bounded(path: &Path) -> Result<Vec<u8>, SpatialError> {
    let len = std::fs::metadata(path).map_err(|e| io(path, e))?.len();
    if len > MAX_FILE_BYTES {
        return Err(io(
            path,
            format!("{len} bytes, more than the {MAX_FILE_BYTES} a spatial model's file may hold"),
        ));
    }
    std::fs::read(path).map_err(|e| io(path, e))
}

/// Fills `params` from the tensors under `prefix`, each checked against the shape it replaces.
fn fill(params: &mut SpatialParams, file: &SafeTensors<'_>, prefix: &str, path: &Path) -> Result<(), SpatialError> {
    let names: Vec<(String, Vec<usize>)> = params.named().into_iter().map(|(n, s, _)| (n, s)).collect();
    for ((name, shape), target) in names.into_iter().zip(params.tensors_mut()) {
        let full = format!("{prefix}{name}");
        let view = file
            .tensor(&full)
            .map_err(|e| io(path, format!("tensor {full}: {e}")))?;
        if view.dtype() != Dtype::F32 || view.shape() != shape.as_slice() {
            return Err(io(
                path,
                format!(
                    "tensor {full} is {:?} {:?}; the configuration needs F32 {shape:?}",
                    view.dtype(),
                    view.shape()
                ),
            ));
        }
        for (t, b) in target.iter_mut().zip(view.data().chunks_exact(4)) {
            *t = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
    Ok(())
}

fn config_of(file_meta: Option<&HashMap<String, String>>, path: &Path) -> Result<SpatialConfig, SpatialError> {
    let text = file_meta.and_then(|m| m.get(CONFIG_KEY)).ok_or_else(|| {
        io(
            path,
            format!("no `{CONFIG_KEY}` in the file's metadata: not a spatial model's file"),
        )
    })?;
    serde_json::from_str(text).map_err(|e| io(path, format!("`{CONFIG_KEY}`: {e}")))
}

fn metadata(net: &SpatialNet) -> Result<HashMap<String, String>, SpatialError> {
    let config = serde_json::to_string(&net.config).map_err(|e| SpatialError::Config(e.to_string()))?;
    Ok(HashMap::from([(CONFIG_KEY.to_owned(), config)]))
}

/// Writes the network's weights and configuration to `path`, atomically.
pub fn save_weights(net: &SpatialNet, path: &Path) -> Result<(), SpatialError> {
    write(path, &tensors(&net.params, ""), metadata(net)?)
}

/// The network saved at `path`.
pub fn load_weights(path: &Path) -> Result<SpatialNet, SpatialError> {
    let bytes = read_bounded(path)?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| io(path, e))?;
    let config = config_of(header.metadata().as_ref(), path)?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| io(path, e))?;
    let mut net = SpatialNet::new(config, 0)?;
    fill(&mut net.params, &file, "", path)?;
    Ok(net)
}

/// Writes the network and Adam's state to `path`, atomically.
pub fn save_checkpoint(net: &SpatialNet, adam: &Adam, path: &Path) -> Result<(), SpatialError> {
    let (first, second) = adam.moments();
    let mut all = tensors(&net.params, "param.");
    all.extend(tensors(first, "adam_first."));
    all.extend(tensors(second, "adam_second."));
    let mut meta = metadata(net)?;
    meta.insert(ADAM_STEP_KEY.to_owned(), adam.step.to_string());
    write(path, &all, meta)
}

/// The network and Adam (at `learning_rate`) saved at `path`.
pub fn load_checkpoint(path: &Path, learning_rate: f64) -> Result<(SpatialNet, Adam), SpatialError> {
    let bytes = read_bounded(path)?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| io(path, e))?;
    let meta = header.metadata().clone();
    let config = config_of(meta.as_ref(), path)?;
    let step: u64 = meta
        .as_ref()
        .and_then(|m| m.get(ADAM_STEP_KEY))
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| io(path, format!("no `{ADAM_STEP_KEY}` in the metadata: not a checkpoint")))?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| io(path, e))?;
    let mut net = SpatialNet::new(config, 0)?;
    fill(&mut net.params, &file, "param.", path)?;
    let (mut first, mut second) = (net.params.zeros_like(), net.params.zeros_like());
    fill(&mut first, &file, "adam_first.", path)?;
    fill(&mut second, &file, "adam_second.", path)?;
    Ok((net, Adam::resume(learning_rate, step, first, second)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SpatialConfig {
        SpatialConfig {
            input_size: 16,
            encoder: vec![4, 6],
            decoder: vec![3, 5],
            hidden_dim: 7,
            theta_bins: 8,
            length_bins: 3,
            ..SpatialConfig::standard()
        }
    }

    #[test]
    fn weights_and_checkpoints_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let net = SpatialNet::new(small(), 9).unwrap();
        save_weights(&net, &dir.path().join("w.safetensors")).unwrap();
        let back = load_weights(&dir.path().join("w.safetensors")).unwrap();
        assert_eq!((back.config, back.params), (net.config.clone(), net.params.clone()));

        let mut adam = Adam::new(&net.params, 1e-3);
        let mut trained = net.clone();
        let grads = SpatialNet::new(small(), 10).unwrap().params;
        adam.update(&mut trained.params, grads);
        save_checkpoint(&trained, &adam, &dir.path().join("c.safetensors")).unwrap();
        let (net2, adam2) = load_checkpoint(&dir.path().join("c.safetensors"), 1e-3).unwrap();
        assert_eq!(net2.params, trained.params);
        assert_eq!(adam2.step, 1);
        assert_eq!(adam2.moments().0, adam.moments().0);
        assert_eq!(adam2.moments().1, adam.moments().1);
    }

    #[test]
    fn a_file_of_another_shape_or_no_spatial_model_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        let mut net = SpatialNet::new(small(), 9).unwrap();
        save_weights(&net, &path).unwrap();
        net.config.hidden_dim = 8;
        let other = SpatialNet::new(net.config.clone(), 1).unwrap();
        let mut meta = metadata(&other).unwrap();
        meta.remove(ADAM_STEP_KEY);
        write(&path, &tensors(&SpatialNet::new(small(), 9).unwrap().params, ""), meta).unwrap();
        let err = load_weights(&path).unwrap_err().to_string();
        assert!(err.contains("hidden.weight") && err.contains("w.safetensors"), "{err}");

        std::fs::write(&path, b"not a safetensors file").unwrap();
        assert!(load_weights(&path).unwrap_err().to_string().contains("w.safetensors"));
        assert!(load_checkpoint(&dir.path().join("missing"), 1e-3).is_err());
    }
}
