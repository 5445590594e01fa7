//! The native feature format: one safetensors file, one F32 tensor `[36, dim]` per key
//! (`"{scan}_{vp}"` for views, `"{scan}_{path_id}_{here}_{other}"` for inpainted views), read
//! through a memory map. `__metadata__` holds `format`, `kind` (views | inpaint), `dim`, `num_views`.

use std::collections::{HashMap, HashSet};
use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::RwLock;

use memmap2::Mmap;
use safetensors::tensor::{Dtype, Metadata, SafeTensors, TensorInfo};

use super::{
    FeatureError, FeatureStore, InpaintStore, NUM_VIEWS, ViewFeatures, inpaint_key, view_key,
};

/// Value of `__metadata__["format"]`.
pub const FORMAT: &str = "obvln-features-v1";

/// What a feature file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureKind {
    /// `pth_vit_base_patch16_224_imagenet.hdf5`-style keys `"{scan}_{vp}"`.
    Views,
    /// `inpaint_features.hdf5`-style keys `"{scan}_{path_id}_{here}_{other}"`.
    Inpaint,
}

impl FeatureKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FeatureKind::Views => "views",
            FeatureKind::Inpaint => "inpaint",
        }
    }
}

impl std::str::FromStr for FeatureKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "views" => Ok(FeatureKind::Views),
            "inpaint" => Ok(FeatureKind::Inpaint),
            _ => Err(format!("unknown feature kind {s:?} (views | inpaint)")),
        }
    }
}

/// Memory-mapped safetensors feature store; implements [`FeatureStore`] and [`InpaintStore`].
pub struct SafetensorsFeatureStore {
    file: String,
    mmap: Mmap,
    data_start: usize,
    index: HashMap<String, (usize, usize)>,
    dim: usize,
    metadata: HashMap<String, String>,
    cache: Option<RwLock<HashMap<String, ViewFeatures>>>,
}

impl std::fmt::Debug for SafetensorsFeatureStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetensorsFeatureStore")
            .field("file", &self.file)
            .field("keys", &self.index.len())
            .field("dim", &self.dim)
            .finish()
    }
}

impl SafetensorsFeatureStore {
    /// Opens and validates `path` (every tensor F32 `[36, dim]` with one common dim).
    pub fn open(path: &Path) -> Result<Self, FeatureError> {
        let name = path.display().to_string();
        let invalid = |problem: String| FeatureError::Invalid {
            file: name.clone(),
            problem,
        };
        let f = File::open(path).map_err(|e| obvln_io::IoError::io(path, e))?;
        // SAFETY: the map is read-only; like every mmap reader we require that the file is not
        // truncated or rewritten while open (writers here replace files by rename, which is safe).
        let mmap = unsafe { Mmap::map(&f) }.map_err(|e| obvln_io::IoError::io(path, e))?;
        let (n, meta): (usize, Metadata) = SafeTensors::read_metadata(&mmap)
            .map_err(|e| invalid(format!("not a safetensors file: {e}")))?;
        let metadata = meta.metadata().clone().unwrap_or_default();
        let mut dim = match metadata.get("dim") {
            Some(d) => Some(
                d.parse::<usize>()
                    .map_err(|_| invalid(format!("bad metadata dim {d:?}")))?,
            ),
            None => None,
        };
        let mut index = HashMap::new();
        for (key, info) in meta.tensors() {
            if info.dtype != Dtype::F32 {
                return Err(invalid(format!(
                    "key {key:?} has dtype {:?}, expected F32",
                    info.dtype
                )));
            }
            let d = *dim.get_or_insert(info.shape.get(1).copied().unwrap_or(0));
            if info.shape != [NUM_VIEWS, d] {
                return Err(FeatureError::BadShape {
                    file: name,
                    key,
                    found: info.shape.clone(),
                    expected: vec![NUM_VIEWS, d],
                });
            }
            index.insert(key, info.data_offsets);
        }
        let dim = dim.ok_or_else(|| invalid("no tensors and no dim in the metadata".into()))?;
        if dim == 0 {
            return Err(invalid("feature dimension 0".into()));
        }
        Ok(SafetensorsFeatureStore {
            file: name,
            mmap,
            data_start: 8 + n,
            index,
            dim,
            metadata,
            cache: None,
        })
    }

    /// Keeps every decoded panorama in memory after its first use (DUET's in-memory feature cache).
    pub fn with_cache(mut self) -> Self {
        self.cache = Some(RwLock::new(HashMap::new()));
        self
    }

    /// The file this store reads.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// `__metadata__["kind"]` if it names a known kind.
    pub fn kind(&self) -> Option<FeatureKind> {
        self.metadata.get("kind").and_then(|k| k.parse().ok())
    }

    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    pub fn len(&self) -> usize {
        self.index.len()
    }

    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    pub fn contains(&self, key: &str) -> bool {
        self.index.contains_key(key)
    }

    /// All keys, sorted.
    pub fn keys(&self) -> Vec<&str> {
        let mut k: Vec<&str> = self.index.keys().map(String::as_str).collect();
        k.sort_unstable();
        k
    }

    /// The 36 × dim floats of `key`, or `None` when absent; a NaN or infinite value is an error
    /// naming the key, view and column (checked when a key is first decoded).
    pub fn get(&self, key: &str) -> Result<Option<ViewFeatures>, FeatureError> {
        if let Some(cache) = &self.cache
            && let Some(v) = cache.read().ok().and_then(|c| c.get(key).cloned())
        {
            return Ok(Some(v));
        }
        let Some(&(s, e)) = self.index.get(key) else {
            return Ok(None);
        };
        let bytes = &self.mmap[self.data_start + s..self.data_start + e];
        let v: ViewFeatures = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect::<Vec<_>>()
            .into();
        check_finite(&self.file, key, self.dim, &v)?;
        if let Some(cache) = &self.cache
            && let Ok(mut c) = cache.write()
        {
            c.insert(key.to_string(), v.clone());
        }
        Ok(Some(v))
    }
}

/// A feature vector must be finite: NaN or ±inf is an error naming the file, key, view and column.
pub(crate) fn check_finite(
    file: &str,
    key: &str,
    dim: usize,
    values: &[f32],
) -> Result<(), FeatureError> {
    match values.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(FeatureError::NonFinite {
            file: file.to_string(),
            key: key.to_string(),
            view: i / dim,
            column: i % dim,
            value: values[i],
        }),
    }
}

impl FeatureStore for SafetensorsFeatureStore {
    fn dim(&self) -> usize {
        self.dim
    }

    fn views(&self, scan: &str, viewpoint: &str) -> Result<ViewFeatures, FeatureError> {
        let key = view_key(scan, viewpoint);
        self.get(&key)?.ok_or(FeatureError::MissingKey {
            file: self.file.clone(),
            key,
        })
    }
}

impl InpaintStore for SafetensorsFeatureStore {
    fn dim(&self) -> usize {
        self.dim
    }

    fn inpainted(
        &self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
    ) -> Result<Option<ViewFeatures>, FeatureError> {
        self.get(&inpaint_key(scan, path_id, here, other))
    }
}

/// Streams a feature file to `path` atomically: the header lists `keys` (in this order, each
/// F32 `[36, dim]`), then `fill(i, key, buf)` writes the 36 × dim floats of key i into `buf`
/// (all finite). On any error (including one returned by `fill`) no file is left behind.
pub fn write_features_with<F>(
    path: &Path,
    dim: usize,
    kind: FeatureKind,
    keys: &[String],
    mut fill: F,
) -> Result<(), FeatureError>
where
    F: FnMut(usize, &str, &mut [f32]) -> Result<(), FeatureError>,
{
    let name = path.display().to_string();
    let invalid = |problem: String| FeatureError::Invalid {
        file: name.clone(),
        problem,
    };
    if dim == 0 {
        return Err(invalid("feature dimension 0".into()));
    }
    let mut seen = HashSet::with_capacity(keys.len());
    if let Some(k) = keys.iter().find(|k| !seen.insert(k.as_str())) {
        return Err(invalid(format!("duplicate key {k:?}")));
    }
    let size = NUM_VIEWS * dim * 4;
    let infos: Vec<(String, TensorInfo)> = keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            (
                k.clone(),
                TensorInfo {
                    dtype: Dtype::F32,
                    shape: vec![NUM_VIEWS, dim],
                    data_offsets: (i * size, (i + 1) * size),
                },
            )
        })
        .collect();
    let meta: HashMap<String, String> = [
        ("format", FORMAT.to_string()),
        ("kind", kind.as_str().to_string()),
        ("dim", dim.to_string()),
        ("num_views", NUM_VIEWS.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let metadata = Metadata::new(Some(meta), infos).map_err(|e| invalid(e.to_string()))?;
    // `Metadata` keeps `__metadata__` in a HashMap: re-sort it so the file is byte-deterministic.
    let mut value = serde_json::to_value(&metadata).map_err(|e| invalid(e.to_string()))?;
    if let Some(meta) = value
        .get_mut("__metadata__")
        .and_then(|m| m.as_object_mut())
    {
        let sorted: std::collections::BTreeMap<String, serde_json::Value> =
            std::mem::take(meta).into_iter().collect();
        meta.extend(sorted);
    }
    let mut header = serde_json::to_string(&value)
        .map_err(|e| invalid(e.to_string()))?
        .into_bytes();
    header.resize(header.len().next_multiple_of(8), b' ');

    let mut fill_error: Option<FeatureError> = None;
    let result = obvln_io::atomic_write(path, |w| {
        w.write_all(&(header.len() as u64).to_le_bytes())?;
        w.write_all(&header)?;
        let mut buf = vec![0f32; NUM_VIEWS * dim];
        let mut bytes = vec![0u8; size];
        for (i, key) in keys.iter().enumerate() {
            buf.fill(0.0);
            if let Err(e) =
                fill(i, key, &mut buf).and_then(|()| check_finite(&name, key, dim, &buf))
            {
                fill_error = Some(e);
                return Err(std::io::Error::other("feature source failed"));
            }
            for (c, x) in bytes.chunks_exact_mut(4).zip(&buf) {
                c.copy_from_slice(&x.to_le_bytes());
            }
            w.write_all(&bytes)?;
        }
        Ok(())
    });
    match (result, fill_error) {
        (_, Some(e)) => Err(e),
        (Err(e), None) => Err(e.into()),
        (Ok(()), None) => Ok(()),
    }
}

/// Collects features in memory, then writes one safetensors file ([`write_features_with`]).
#[derive(Debug, Clone)]
pub struct FeatureWriter {
    dim: usize,
    kind: FeatureKind,
    items: std::collections::BTreeMap<String, Vec<f32>>,
}

impl FeatureWriter {
    pub fn new(dim: usize, kind: FeatureKind) -> Self {
        FeatureWriter {
            dim,
            kind,
            items: Default::default(),
        }
    }

    /// Adds `key`; `views` must hold 36 × dim floats; a key may be added once.
    pub fn insert(&mut self, key: impl Into<String>, views: Vec<f32>) -> Result<(), FeatureError> {
        let key = key.into();
        if views.len() != NUM_VIEWS * self.dim {
            return Err(FeatureError::BadShape {
                file: "<FeatureWriter>".into(),
                key,
                found: vec![views.len()],
                expected: vec![NUM_VIEWS * self.dim],
            });
        }
        if self.items.contains_key(&key) {
            return Err(FeatureError::Invalid {
                file: "<FeatureWriter>".into(),
                problem: format!("duplicate key {key:?}"),
            });
        }
        self.items.insert(key, views);
        Ok(())
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Writes all keys (sorted) to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<(), FeatureError> {
        let keys: Vec<String> = self.items.keys().cloned().collect();
        write_features_with(path, self.dim, self.kind, &keys, |_, k, buf| {
            buf.copy_from_slice(&self.items[k]);
            Ok(())
        })
    }
}

/// Convenience: [`FeatureWriter`] from (key, views) pairs, written to `path`.
pub fn write_features<I, K>(
    path: &Path,
    dim: usize,
    kind: FeatureKind,
    items: I,
) -> Result<(), FeatureError>
where
    I: IntoIterator<Item = (K, Vec<f32>)>,
    K: Into<String>,
{
    let mut w = FeatureWriter::new(dim, kind);
    for (k, v) in items {
        w.insert(k, v)?;
    }
    w.write(path)
}
