//! TensorBoard event files of a run (`[log] tensorboard = true`): every numeric value of every
//! `metrics.jsonl` line becomes a scalar at step `iter`, tagged with its JSON path joined by `/`
//! (`loss`, `grad_norm`, `eval/val_unseen/block1/SR`, `rss_mib`, …), in
//! `<run>/tensorboard/events.out.tfevents.<unix seconds>.obvln`.
//!
//! The format is TensorFlow's: TFRecord framing (`u64` length, masked CRC-32C of the length,
//! data, masked CRC-32C of the data; all little-endian) around protobuf `Event` messages
//! (`tensorflow/core/util/event.proto`: `wall_time` 1, `step` 2, `file_version` 3, `summary` 5;
//! `summary.proto`: `Summary.value` 1, `Value.tag` 1, `Value.simple_value` 2), the first event
//! holding `file_version = "brain.Event:2"` — what tensorboardX's `SummaryWriter.add_scalar`
//! writes for the official code's curves.
//!
//! Why hand-written on `prost` + `crc32c` rather than the `tfrecord` crate: the three messages
//! and the framing are ~100 lines, while `tfrecord` 0.15 (last release 2023) compiles all of
//! TensorFlow's generated protos and pulls prost 0.12 next to the prost 0.14 already in our lock
//! file, thiserror 1, itertools 0.11, `num`, `noisy_float`, `hostname` and `integer-encoding`.
//! `prost` (tokio-rs) and `crc32c` (hardware CRC with a software fallback) are small, widely used
//! and maintained.
//!
//! A resumed run first drops the metric lines after its checkpoint; so that the curves never
//! show those steps twice, the writer starts a new event file from the kept lines and removes
//! the event files of earlier processes (the run lock makes this process the only writer).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use prost::Message;

use crate::error::{Result, TrainError};

/// The event-file directory of a run.
pub const DIR: &str = "tensorboard";
/// The first event's `file_version` (TensorFlow's current event format).
pub const FILE_VERSION: &str = "brain.Event:2";
const FILE_PREFIX: &str = "events.out.tfevents.";
const FILE_SUFFIX: &str = ".obvln";

/// `tensorflow.Event` (the fields we write).
#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(oneof = "event::What", tags = "3, 5")]
    pub what: Option<event::What>,
}

pub mod event {
    /// `Event.what`.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum What {
        #[prost(string, tag = "3")]
        FileVersion(String),
        #[prost(message, tag = "5")]
        Summary(super::Summary),
    }
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value` with a `simple_value` (a oneof member, so 0.0 is still written).
#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(oneof = "summary_value::Value", tags = "2")]
    pub value: Option<summary_value::Value>,
}

pub mod summary_value {
    /// `Summary.Value.value`.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Value {
        #[prost(float, tag = "2")]
        SimpleValue(f32),
    }
}

/// TFRecord's masked CRC-32C (`crc32c.mask` of TensorFlow's `lib/hash/crc32c.h`).
pub fn masked_crc32c(data: &[u8]) -> u32 {
    crc32c::crc32c(data)
        .rotate_right(15)
        .wrapping_add(0xa282_ead8)
}

/// One TFRecord: length, its masked CRC, the data, its masked CRC.
pub fn tfrecord(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

/// The step and scalars of one `metrics.jsonl` line: `iter` is the step; every other number,
/// nested objects included, is a scalar tagged with its JSON path (`eval/val_unseen/r2r/SR`).
/// Non-numbers (null for a non-finite loss, strings, booleans) are left out. `None` without an
/// integer `iter`.
pub fn scalars(line: &serde_json::Value) -> Option<(i64, Vec<(String, f32)>)> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, f32)>) {
        match v {
            serde_json::Value::Number(n) => {
                if let Some(x) = n.as_f64() {
                    out.push((prefix.to_string(), x as f32));
                }
            }
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let tag = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}/{k}")
                    };
                    walk(&tag, x, out);
                }
            }
            _ => {}
        }
    }
    let obj = line.as_object()?;
    let step = obj.get("iter")?.as_i64()?;
    let mut out = Vec::new();
    for (k, v) in obj {
        if k != "iter" {
            walk(k, v, &mut out);
        }
    }
    Some((step, out))
}

fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The encoded records of one metrics line (one event per line, all its scalars in its summary).
fn line_records(line: &serde_json::Value, wall_time: f64) -> Vec<u8> {
    let Some((step, values)) = scalars(line) else {
        return Vec::new();
    };
    if values.is_empty() {
        return Vec::new();
    }
    let ev = Event {
        wall_time,
        step,
        what: Some(event::What::Summary(Summary {
            value: values
                .into_iter()
                .map(|(tag, x)| SummaryValue {
                    tag,
                    value: Some(summary_value::Value::SimpleValue(x)),
                })
                .collect(),
        })),
    };
    tfrecord(&ev.encode_to_vec())
}

/// Appends the events of a run's metrics lines to its event file.
pub struct EventWriter {
    path: PathBuf,
    file: File,
}

impl EventWriter {
    /// Starts a new event file in `dir` (created if needed) holding the header event and the
    /// scalars of `lines` (the metric lines a resumed run keeps), written atomically; the event
    /// files an earlier process wrote there are removed.
    pub fn create(dir: &Path, lines: &[serde_json::Value]) -> Result<Self> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| TrainError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let wall = now();
        let path = dir.join(format!("{FILE_PREFIX}{}{FILE_SUFFIX}", wall as u64));
        let header = Event {
            wall_time: wall,
            step: 0,
            what: Some(event::What::FileVersion(FILE_VERSION.to_string())),
        };
        let mut bytes = tfrecord(&header.encode_to_vec());
        for l in lines {
            bytes.extend(line_records(l, wall));
        }
        for old in event_files(dir)? {
            if old != path {
                std::fs::remove_file(&old).map_err(io(&old))?;
            }
        }
        obvln_io::atomic_write_bytes(&path, &bytes)?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Self { path, file })
    }

    /// The event file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends the scalars of one metrics line (flushed, so TensorBoard sees it at once).
    pub fn write_line(&mut self, line: &serde_json::Value) -> Result<()> {
        let bytes = line_records(line, now());
        if bytes.is_empty() {
            return Ok(());
        }
        let io = |source| TrainError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(&bytes).map_err(io)?;
        self.file.flush().map_err(io)?;
        Ok(())
    }
}

/// The event files this module writes in `dir`, by name.
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(TrainError::Io {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    let mut out: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(FILE_PREFIX) && n.ends_with(FILE_SUFFIX))
        })
        .collect();
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::manual_rotate)] // the mask as TensorFlow writes it
    fn masked_crc_matches_tensorflow() {
        // CRC-32C("123456789") = 0xE3069283 (the standard check value); masked as
        // ((c >> 15) | (c << 17)) + 0xa282ead8
        let c: u32 = 0xE306_9283;
        let masked = ((c >> 15) | (c << 17)).wrapping_add(0xa282_ead8);
        assert_eq!(crc32c::crc32c(b"123456789"), c);
        assert_eq!(masked_crc32c(b"123456789"), masked);
    }

    #[test]
    fn scalars_flatten_json_paths() {
        let line = serde_json::json!({"iter": 20, "loss": 1.5, "note": "x", "nan": null,
            "eval": {"val_unseen/r2r": {"SR": 25.0, "episodes": 4}}});
        let (step, v) = scalars(&line).unwrap();
        assert_eq!(step, 20);
        assert_eq!(
            v,
            vec![
                ("loss".to_string(), 1.5),
                ("eval/val_unseen/r2r/SR".to_string(), 25.0),
                ("eval/val_unseen/r2r/episodes".to_string(), 4.0),
            ]
        );
        assert!(scalars(&serde_json::json!({"loss": 1.0})).is_none());
    }
}
