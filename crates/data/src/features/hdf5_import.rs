//! Import of the official HDF5 feature releases into the native safetensors store (feature
//! `hdf5`): `pth_vit_base_patch16_224_imagenet.hdf5` (key `"{scan}_{vp}"`, (36, 768 + 1000)
//! float64: ViT [CLS] feature ‖ ImageNet logits) and `inpaint_features.hdf5`
//! (key `"{scan}_{path_id}_{vpA}_{vpB}"`, (36, 768) float64). Like DUET's
//! `get_scanvp_feature` (`f[key][...].astype(np.float32)[:, :image_feat_size]`), the first `dim`
//! columns are kept, cast to f32.

use std::collections::{BTreeSet, HashSet};
use std::path::Path;

use super::{FeatureError, FeatureKind, NUM_VIEWS, write_features_with};

/// The widest view feature accepted (the release's is 768 + 1000).
pub const MAX_WIDTH: usize = 1 << 16;

/// What to import.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Columns kept per view (768 for the ViT-B/16 features).
    pub dim: usize,
    pub kind: FeatureKind,
    /// Keys that must be present (e.g. every included viewpoint); any missing one is an error.
    pub expected_keys: Option<Vec<String>>,
    /// Show a progress bar.
    pub progress: bool,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            dim: 768,
            kind: FeatureKind::Views,
            expected_keys: None,
            progress: true,
        }
    }
}

/// Summary of an import.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportReport {
    pub keys: usize,
    /// Distinct column counts found in the source (e.g. {1768}).
    pub source_widths: BTreeSet<usize>,
    pub dim: usize,
}

/// Converts the HDF5 file `src` to a safetensors feature file `out` (written atomically; nothing is
/// left behind on error). Every top-level dataset must be (36, ≥ dim), every value finite.
///
/// On unix the HDF5 library runs in a forked child process: libhdf5 1.10 can crash (a NULL
/// `memcpy`, found by the loader fuzzing) on a damaged file, and a crash must become an error
/// naming the file instead of taking the caller down.
pub fn import_hdf5(
    src: &Path,
    out: &Path,
    opts: &ImportOptions,
) -> Result<ImportReport, FeatureError> {
    #[cfg(unix)]
    {
        isolated::import(src, out, opts)
    }
    #[cfg(not(unix))]
    {
        import_in_process(src, out, opts)
    }
}

/// [`import_hdf5`] in this process.
pub fn import_in_process(
    src: &Path,
    out: &Path,
    opts: &ImportOptions,
) -> Result<ImportReport, FeatureError> {
    let file_name = src.display().to_string();
    let h5 = |key: Option<&str>, e: hdf5::Error| FeatureError::Invalid {
        file: file_name.clone(),
        problem: match key {
            Some(k) => format!("key {k:?}: {e}"),
            None => e.to_string(),
        },
    };
    if opts.dim == 0 {
        return Err(FeatureError::Invalid {
            file: file_name,
            problem: "dim must be positive".into(),
        });
    }
    // read-only, so no lock: a lock fails on the shared file systems such releases often live
    // on (the usual HDF5_USE_FILE_LOCKING=FALSE), and in a forked importer while another
    // thread's child still holds an inherited descriptor of the file
    let file = hdf5::File::with_options()
        .with_fapl(|p| p.file_locking(false))
        .open(src)
        .map_err(|e| h5(None, e))?;
    let mut keys = file.member_names().map_err(|e| h5(None, e))?;
    keys.sort();

    // Pass 1: shapes only.
    let mut source_widths = BTreeSet::new();
    for key in &keys {
        let ds = file.dataset(key).map_err(|e| h5(Some(key), e))?;
        let shape = ds.shape();
        // a damaged header can declare any width: refuse absurd ones before allocating
        if shape.len() != 2 || shape[0] != NUM_VIEWS || shape[1] < opts.dim || shape[1] > MAX_WIDTH
        {
            return Err(FeatureError::BadShape {
                file: file_name,
                key: key.clone(),
                found: shape,
                expected: vec![NUM_VIEWS, opts.dim],
            });
        }
        source_widths.insert(shape[1]);
    }
    if let Some(expected) = &opts.expected_keys {
        let have: HashSet<&str> = keys.iter().map(String::as_str).collect();
        let missing: Vec<&String> = expected
            .iter()
            .filter(|k| !have.contains(k.as_str()))
            .collect();
        if let Some(first) = missing.first() {
            return Err(FeatureError::MissingKey {
                file: file_name,
                key: if missing.len() > 1 {
                    format!(
                        "{first} (and {} more of {} expected)",
                        missing.len() - 1,
                        expected.len()
                    )
                } else {
                    first.to_string()
                },
            });
        }
    }

    // Pass 2: stream the data.
    let pb = if opts.progress {
        obvln_io::progress_bar(keys.len() as u64, "features")
    } else {
        indicatif::ProgressBar::hidden()
    };
    let dim = opts.dim;
    write_features_with(out, dim, opts.kind, &keys, |_, key, buf| {
        let ds = file.dataset(key).map_err(|e| h5(Some(key), e))?;
        let width = ds.shape()[1];
        let raw: Vec<f64> = ds.read_raw::<f64>().map_err(|e| h5(Some(key), e))?;
        if raw.len() != NUM_VIEWS * width {
            return Err(FeatureError::BadShape {
                file: src.display().to_string(),
                key: key.to_string(),
                found: vec![raw.len()],
                expected: vec![NUM_VIEWS * width],
            });
        }
        for (row, dst) in raw.chunks_exact(width).zip(buf.chunks_exact_mut(dim)) {
            for (d, s) in dst.iter_mut().zip(row) {
                *d = *s as f32;
            }
        }
        // NaN, ±inf and values beyond f32's range (which the cast made infinite)
        super::safetensors_store::check_finite(&src.display().to_string(), key, dim, buf)?;
        pb.inc(1);
        Ok(())
    })?;
    pb.finish_and_clear();
    tracing::info!(keys = keys.len(), dim, out = %out.display(), "imported {}", src.display());
    Ok(ImportReport {
        keys: keys.len(),
        source_widths,
        dim,
    })
}

/// Writes an inpaint feature store (ours, `{scan}_{path_id}_{vpA}_{vpB}` keys) as the released
/// `inpaint_features.hdf5`: one float64 (36, dim) gzip dataset per key with the attributes of
/// `VLN-DUET/preprocess/compute_feature.py` (`scanId`, `pathId`, `edge_0`, `edge_1`, `image_w`
/// 640, `image_h` 480, `vfov` 60). Written to a temporary file and renamed: no partial output.
pub fn export_inpaint_hdf5(
    store: &super::SafetensorsFeatureStore,
    out: &Path,
) -> Result<usize, FeatureError> {
    use std::str::FromStr;

    use hdf5::types::VarLenUnicode;

    let name = out.display().to_string();
    let h5 = |key: &str, e: hdf5::Error| FeatureError::Invalid {
        file: name.clone(),
        problem: format!("key {key:?}: {e}"),
    };
    let mut tmp_name = out.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = out.with_file_name(tmp_name);
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| obvln_io::IoError::io(dir, e))?;
    }
    let dim = super::InpaintStore::dim(store);
    let keys: Vec<String> = store.keys().into_iter().map(String::from).collect();
    let result = (|| -> Result<(), FeatureError> {
        let file = hdf5::File::create(&tmp).map_err(|e| h5("", e))?;
        for key in &keys {
            let parts: Vec<&str> = key.split('_').collect();
            let [scan, path_id, a, b] = parts[..] else {
                return Err(FeatureError::Invalid {
                    file: store.file().to_string(),
                    problem: format!("key {key:?} is not {{scan}}_{{path_id}}_{{vpA}}_{{vpB}}"),
                });
            };
            let v = store.get(key)?.ok_or_else(|| FeatureError::MissingKey {
                file: store.file().to_string(),
                key: key.clone(),
            })?;
            let data: Vec<f64> = v.iter().map(|&x| x as f64).collect();
            let arr = ndarray::Array2::from_shape_vec((NUM_VIEWS, dim), data).map_err(|e| {
                FeatureError::Invalid {
                    file: store.file().to_string(),
                    problem: format!("key {key:?}: {e}"),
                }
            })?;
            let ds = file
                .new_dataset_builder()
                .deflate(4)
                .with_data(&arr)
                .create(key.as_str())
                .map_err(|e| h5(key, e))?;
            for (attr, value) in [
                ("scanId", scan),
                ("pathId", path_id),
                ("edge_0", a),
                ("edge_1", b),
            ] {
                let text = VarLenUnicode::from_str(value).map_err(|e| FeatureError::Invalid {
                    file: name.clone(),
                    problem: format!("key {key:?}: attribute {attr}: {e}"),
                })?;
                ds.new_attr::<VarLenUnicode>()
                    .shape(())
                    .create(attr)
                    .and_then(|at| at.write_scalar(&text))
                    .map_err(|e| h5(key, e))?;
            }
            for (attr, value) in [("image_w", 640i64), ("image_h", 480), ("vfov", 60)] {
                ds.new_attr::<i64>()
                    .shape(())
                    .create(attr)
                    .and_then(|at| at.write_scalar(&value))
                    .map_err(|e| h5(key, e))?;
            }
        }
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, out).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            obvln_io::IoError::io(out, e).into()
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
    .map(|()| keys.len())
}

#[cfg(unix)]
mod isolated {
    use std::fs::File;
    use std::io::{Read, Write};
    use std::os::fd::FromRawFd;
    use std::path::Path;
    use std::sync::Once;
    use std::sync::atomic::{AtomicBool, Ordering};

    use serde::{Deserialize, Serialize};

    use super::{ImportOptions, ImportReport, import_in_process};
    use crate::features::FeatureError;

    /// What the child sends back through the pipe.
    #[derive(Serialize, Deserialize)]
    enum Wire {
        Ok {
            keys: usize,
            source_widths: Vec<usize>,
            dim: usize,
        },
        MissingKey {
            file: String,
            key: String,
        },
        BadShape {
            file: String,
            key: String,
            found: Vec<usize>,
            expected: Vec<usize>,
        },
        NonFinite {
            file: String,
            key: String,
            view: usize,
            column: usize,
            /// `f32::to_bits` (JSON has no NaN)
            value_bits: u32,
        },
        Invalid {
            file: String,
            problem: String,
        },
    }

    impl From<Result<ImportReport, FeatureError>> for Wire {
        fn from(r: Result<ImportReport, FeatureError>) -> Self {
            match r {
                Ok(rep) => Wire::Ok {
                    keys: rep.keys,
                    source_widths: rep.source_widths.into_iter().collect(),
                    dim: rep.dim,
                },
                Err(FeatureError::MissingKey { file, key }) => Wire::MissingKey { file, key },
                Err(FeatureError::BadShape {
                    file,
                    key,
                    found,
                    expected,
                }) => Wire::BadShape {
                    file,
                    key,
                    found,
                    expected,
                },
                Err(FeatureError::NonFinite {
                    file,
                    key,
                    view,
                    column,
                    value,
                }) => Wire::NonFinite {
                    file,
                    key,
                    view,
                    column,
                    value_bits: value.to_bits(),
                },
                Err(FeatureError::Invalid { file, problem }) => Wire::Invalid { file, problem },
                Err(e @ FeatureError::Io(_)) => Wire::Invalid {
                    file: String::new(),
                    problem: e.to_string(),
                },
            }
        }
    }

    impl From<Wire> for Result<ImportReport, FeatureError> {
        fn from(w: Wire) -> Self {
            match w {
                Wire::Ok {
                    keys,
                    source_widths,
                    dim,
                } => Ok(ImportReport {
                    keys,
                    source_widths: source_widths.into_iter().collect(),
                    dim,
                }),
                Wire::MissingKey { file, key } => Err(FeatureError::MissingKey { file, key }),
                Wire::BadShape {
                    file,
                    key,
                    found,
                    expected,
                } => Err(FeatureError::BadShape {
                    file,
                    key,
                    found,
                    expected,
                }),
                Wire::NonFinite {
                    file,
                    key,
                    view,
                    column,
                    value_bits,
                } => Err(FeatureError::NonFinite {
                    file,
                    key,
                    view,
                    column,
                    value: f32::from_bits(value_bits),
                }),
                Wire::Invalid { file, problem } => Err(FeatureError::Invalid { file, problem }),
            }
        }
    }

    /// Set in a forked child only.
    static IN_CHILD: AtomicBool = AtomicBool::new(false);

    /// Installs (once, in the parent) a panic hook that is silent in a forked child and otherwise
    /// the previous hook. The child must not install one itself: `set_hook` takes a process-wide
    /// lock, and a lock that another thread of the parent held at the fork stays held forever in
    /// the child.
    fn quiet_child_panics() {
        static INSTALL: Once = Once::new();
        INSTALL.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                if !IN_CHILD.load(Ordering::Relaxed) {
                    previous(info);
                }
            }));
        });
    }

    /// The forked child of [`import`]: imports, sends the result through the pipe, exits.
    fn child(fds: [i32; 2], src: &Path, out: &Path, opts: &ImportOptions) -> ! {
        // Keep only stdio and the pipe's write end (moved to descriptor 3): the descriptors the
        // other threads of the parent had open (their HDF5 files with their locks among them)
        // must not live on in this process.
        // SAFETY: descriptors of this process only; nothing in the child uses the closed ones.
        let write_end = unsafe {
            if fds[1] != 3 && libc::dup2(fds[1], 3) != 3 {
                libc::_exit(2);
            }
            libc::close_range(4, libc::c_uint::MAX, 0);
            3
        };
        // a panic inside the HDF5 bindings (e.g. a damaged header's absurd size) is reported
        // through the pipe like any other error, silently (see `quiet_child_panics`)
        IN_CHILD.store(true, Ordering::Relaxed);
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            import_in_process(src, out, opts)
        }))
        .unwrap_or_else(|payload| {
            let why = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(FeatureError::Invalid {
                file: src.display().to_string(),
                problem: format!("the HDF5 reader failed on the damaged file ({why})"),
            })
        });
        let message = serde_json::to_vec(&Wire::from(result)).unwrap_or_default();
        // SAFETY: descriptor 3 is the open write end of the pipe, owned by this File from here on.
        let mut pipe = unsafe { File::from_raw_fd(write_end) };
        let code = i32::from(pipe.write_all(&message).is_err());
        drop(pipe);
        // SAFETY: leaves the child without running the parent's exit handlers or destructors.
        unsafe { libc::_exit(code) };
    }

    pub(super) fn import(
        src: &Path,
        out: &Path,
        opts: &ImportOptions,
    ) -> Result<ImportReport, FeatureError> {
        let file = src.display().to_string();
        let os_error = |what: &str| FeatureError::Invalid {
            file: file.clone(),
            problem: format!("{what}: {}", std::io::Error::last_os_error()),
        };
        quiet_child_panics();
        let mut fds = [0i32; 2];
        // SAFETY: `fds` has room for the two descriptors pipe(2) writes.
        if unsafe { libc::pipe(fds.as_mut_ptr()) } != 0 {
            return Err(os_error("pipe"));
        }
        // Fork while holding the hdf5 crate's global (reentrant) lock, so that no other thread of
        // this process is inside the library in the child's copy, and run the child entirely
        // inside the lock: the child never releases it, because releasing a lock that another
        // thread of the parent was waiting for would hand it to that thread, which does not
        // exist in the child (the child would then wait for it forever at its next HDF5 call).
        // SAFETY: the child only runs the import, writes to the pipe and `_exit`s.
        let pid = hdf5::sync::sync(|| {
            let pid = unsafe { libc::fork() };
            if pid == 0 {
                child(fds, src, out, opts);
            }
            pid
        });
        if pid < 0 {
            // SAFETY: both descriptors are ours and open.
            unsafe {
                libc::close(fds[0]);
                libc::close(fds[1]);
            }
            return Err(os_error("fork"));
        }
        // SAFETY: the write end belongs to the child now; fds[0] is owned by the File below.
        unsafe { libc::close(fds[1]) };
        let mut pipe = unsafe { File::from_raw_fd(fds[0]) };
        let mut message = Vec::new();
        let read = pipe.read_to_end(&mut message);
        let mut status = 0i32;
        // SAFETY: waits for our own child.
        unsafe { libc::waitpid(pid, &mut status, 0) };
        let answer = serde_json::from_slice::<Wire>(&message).ok();
        // a child that crashed or failed may leave its temporary output (`<out>.<child pid>.tmp`)
        let remove_partial = || {
            if let Some(name) = out.file_name() {
                let mut tmp = name.to_os_string();
                tmp.push(format!(".{pid}.tmp"));
                let _ = std::fs::remove_file(out.with_file_name(tmp));
            }
        };
        match (answer, read) {
            (Some(w), Ok(_)) if libc::WIFEXITED(status) => {
                let result: Result<ImportReport, FeatureError> = w.into();
                if result.is_err() {
                    remove_partial();
                }
                result
            }
            _ => {
                remove_partial();
                let how = if libc::WIFSIGNALED(status) {
                    format!("signal {}", libc::WTERMSIG(status))
                } else {
                    format!("exit status {}", libc::WEXITSTATUS(status))
                };
                Err(FeatureError::Invalid {
                    file,
                    problem: format!(
                        "the HDF5 library crashed reading the file ({how}): it is damaged or not \
                         an HDF5 file"
                    ),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{FeatureStore, InpaintStore, SafetensorsFeatureStore};

    /// HDF5 locks the files it opens; an importer forked by one test while another test has a
    /// file open would inherit that descriptor (and its lock) until it closes it. One test at a
    /// time.
    fn serial() -> std::sync::MutexGuard<'static, ()> {
        static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
        SERIAL.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Value of (key index k, view v, column c) in the test files.
    fn val(k: usize, v: usize, c: usize) -> f64 {
        k as f64 * 1000.0 + v as f64 + c as f64 * 0.001 + 1.0 / 3.0
    }

    fn write_h5(path: &Path, datasets: &[(&str, usize, usize)]) {
        let f = hdf5::File::create(path).unwrap();
        for (k, (name, rows, cols)) in datasets.iter().enumerate() {
            let data: Vec<f64> = (0..rows * cols)
                .map(|i| val(k, i / cols, i % cols))
                .collect();
            let arr = ndarray::Array2::from_shape_vec((*rows, *cols), data).unwrap();
            f.new_dataset_builder()
                .deflate(4)
                .with_data(&arr)
                .create(*name)
                .unwrap();
        }
    }

    #[test]
    fn imports_views_keeping_first_dim_columns_as_f32() {
        let _g = serial();
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("vit.hdf5");
        // Two panoramas, 36 × (8 + 5) like the 768 + 1000 layout.
        write_h5(&src, &[("scanA_vp1", 36, 13), ("scanA_vp0", 36, 13)]);
        let out = dir.path().join("views.safetensors");
        let opts = ImportOptions {
            dim: 8,
            progress: false,
            ..Default::default()
        };
        let rep = import_hdf5(&src, &out, &opts).unwrap();
        assert_eq!(rep.keys, 2);
        assert_eq!(rep.source_widths, BTreeSet::from([13]));
        let store = SafetensorsFeatureStore::open(&out).unwrap();
        assert_eq!(FeatureStore::dim(&store), 8);
        assert_eq!(store.kind(), Some(FeatureKind::Views));
        let v = store.views("scanA", "vp1").unwrap();
        assert_eq!(v.len(), 36 * 8);
        // dataset index 0 is scanA_vp1 (creation order), view 5, column 7
        assert_eq!(v[5 * 8 + 7], val(0, 5, 7) as f32);
        let w = store.views("scanA", "vp0").unwrap();
        assert_eq!(w[35 * 8], val(1, 35, 0) as f32);
        let e = store.views("scanA", "vp2").unwrap_err();
        assert!(
            e.to_string().contains("scanA_vp2") && e.to_string().contains("views.safetensors"),
            "{e}"
        );
    }

    #[test]
    fn imports_inpaint_file() {
        let _g = serial();
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("inpaint_features.hdf5");
        write_h5(&src, &[("S_12_a_b", 36, 6)]);
        let out = dir.path().join("inpaint.safetensors");
        let opts = ImportOptions {
            dim: 6,
            kind: FeatureKind::Inpaint,
            progress: false,
            ..Default::default()
        };
        import_hdf5(&src, &out, &opts).unwrap();
        let store = SafetensorsFeatureStore::open(&out).unwrap();
        let v = store.inpainted("S", "12", "a", "b").unwrap().unwrap();
        assert_eq!(v[6 * 3 + 2], val(0, 3, 2) as f32);
        assert!(store.inpainted("S", "12", "b", "a").unwrap().is_none());
    }

    #[test]
    fn inpaint_store_exports_to_the_release_hdf5_layout_and_imports_back() {
        let _g = serial();
        use crate::features::{FeatureWriter, InpaintStore};
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("inpaint.safetensors");
        let mut w = FeatureWriter::new(5, FeatureKind::Inpaint);
        for (k, key) in ["S1_12_a_b", "S1_12_b_a", "S2_7_c_d"].iter().enumerate() {
            w.insert(
                *key,
                (0..36 * 5).map(|i| (k * 1000 + i) as f32 * 0.25).collect(),
            )
            .unwrap();
        }
        w.write(&src).unwrap();
        let store = SafetensorsFeatureStore::open(&src).unwrap();
        let h5 = dir.path().join("inpaint_features.hdf5");
        assert_eq!(export_inpaint_hdf5(&store, &h5).unwrap(), 3);
        {
            // every handle of the file closed before the import opens it again
            let f = hdf5::File::open(&h5).unwrap();
            let ds = f.dataset("S1_12_b_a").unwrap();
            assert_eq!(ds.shape(), vec![36, 5]);
            assert_eq!(ds.dtype().unwrap().size(), 8, "float64");
            let attr = |n: &str| {
                ds.attr(n)
                    .unwrap()
                    .read_scalar::<hdf5::types::VarLenUnicode>()
                    .unwrap()
                    .to_string()
            };
            assert_eq!(
                [
                    attr("scanId"),
                    attr("pathId"),
                    attr("edge_0"),
                    attr("edge_1")
                ],
                ["S1", "12", "b", "a"]
            );
            assert_eq!(
                ds.attr("image_w").unwrap().read_scalar::<i64>().unwrap(),
                640
            );
        }
        let back = dir.path().join("back.safetensors");
        let opts = ImportOptions {
            dim: 5,
            kind: FeatureKind::Inpaint,
            progress: false,
            ..Default::default()
        };
        import_hdf5(&h5, &back, &opts).unwrap();
        let again = SafetensorsFeatureStore::open(&back).unwrap();
        for (s, p, a, b) in [
            ("S1", "12", "a", "b"),
            ("S1", "12", "b", "a"),
            ("S2", "7", "c", "d"),
        ] {
            assert_eq!(
                again.inpainted(s, p, a, b).unwrap(),
                store.inpainted(s, p, a, b).unwrap()
            );
        }
        // a key that is not {scan}_{path}_{a}_{b}: an error, no file
        let odd = dir.path().join("odd.safetensors");
        let mut w = FeatureWriter::new(5, FeatureKind::Inpaint);
        w.insert("S_1_a", vec![0.0; 36 * 5]).unwrap();
        w.write(&odd).unwrap();
        let out = dir.path().join("odd.hdf5");
        let e =
            export_inpaint_hdf5(&SafetensorsFeatureStore::open(&odd).unwrap(), &out).unwrap_err();
        assert!(e.to_string().contains("S_1_a"), "{e}");
        assert!(!out.exists());
    }

    /// A file found by `tests/fuzz_loaders.rs` (a byte-flipped import base) on which libhdf5 1.10.8
    /// segfaults in `memcpy`: the import reports it as an error naming the file.
    #[test]
    fn a_file_that_crashes_libhdf5_is_an_error_naming_it() {
        let _g = serial();
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("damaged.hdf5");
        let crash =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/hdf5_crash.hdf5");
        std::fs::copy(&crash, &src).unwrap();
        let out = dir.path().join("o.safetensors");
        let opts = ImportOptions {
            dim: 4,
            progress: false,
            ..Default::default()
        };
        let e = import_hdf5(&src, &out, &opts).unwrap_err();
        assert!(e.to_string().contains("damaged.hdf5"), "{e}");
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "only the source is left"
        );
    }

    #[test]
    fn non_finite_and_out_of_f32_range_values_are_errors_naming_the_key() {
        let _g = serial();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("o.safetensors");
        let opts = ImportOptions {
            dim: 4,
            progress: false,
            ..Default::default()
        };
        for (bad, shown) in [(f64::NAN, "NaN"), (f64::INFINITY, "inf"), (1e300, "inf")] {
            let src = dir.path().join("nan.hdf5");
            let f = hdf5::File::create(&src).unwrap();
            for (name, poisoned) in [("S_a", false), ("S_b", true)] {
                let mut data = vec![0.5f64; 36 * 6];
                if poisoned {
                    data[7 * 6 + 2] = bad;
                }
                let arr = ndarray::Array2::from_shape_vec((36, 6), data).unwrap();
                f.new_dataset_builder()
                    .with_data(&arr)
                    .create(name)
                    .unwrap();
            }
            drop(f);
            let e = import_hdf5(&src, &out, &opts).unwrap_err();
            assert!(
                matches!(&e, FeatureError::NonFinite { key, view: 7, column: 2, file, .. }
                    if key == "S_b" && file.ends_with("nan.hdf5")),
                "{e}"
            );
            assert!(e.to_string().contains(shown), "{e}");
            assert!(!out.exists());
        }
    }

    #[test]
    fn wrong_shape_and_missing_keys_are_errors_without_output() {
        let _g = serial();
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("bad.hdf5");
        write_h5(&src, &[("S_a", 36, 10), ("S_b", 35, 10)]);
        let out = dir.path().join("o.safetensors");
        let opts = ImportOptions {
            dim: 8,
            progress: false,
            ..Default::default()
        };
        let e = import_hdf5(&src, &out, &opts).unwrap_err();
        assert!(
            matches!(&e, FeatureError::BadShape { key, .. } if key == "S_b"),
            "{e}"
        );
        assert!(!out.exists());
        let narrow = ImportOptions {
            dim: 11,
            progress: false,
            ..Default::default()
        };
        let src2 = dir.path().join("ok.hdf5");
        write_h5(&src2, &[("S_a", 36, 10)]);
        assert!(matches!(
            import_hdf5(&src2, &out, &narrow),
            Err(FeatureError::BadShape { .. })
        ));
        let expect = ImportOptions {
            dim: 8,
            progress: false,
            expected_keys: Some(vec!["S_a".into(), "S_z".into()]),
            ..Default::default()
        };
        let e = import_hdf5(&src2, &out, &expect).unwrap_err();
        assert!(
            matches!(&e, FeatureError::MissingKey { key, .. } if key == "S_z"),
            "{e}"
        );
        assert!(!out.exists());
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            2,
            "no temp files left"
        );
        let e = import_hdf5(&dir.path().join("none.hdf5"), &out, &opts).unwrap_err();
        assert!(e.to_string().contains("none.hdf5"), "{e}");
    }
}
