//! `[log] tensorboard = true`: the event file, read back with a TFRecord / protobuf reader written
//! here from the format's definition (not with the writer's code), holds exactly the scalars of
//! `metrics.jsonl`, also after a resume.

mod common;

use common::*;

use std::path::{Path, PathBuf};

use train::Config;

fn config(root: &Path, runs: &Path, tensorboard: bool) -> Config {
    let text = format!(
        "{}\n[log]\ntensorboard = {tensorboard}\n",
        tiny_duet_toml(root, runs, "tb", 4)
    );
    Config::from_toml(&text, Path::new("test.toml")).expect("config")
}

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), bit by bit.
fn crc32c(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x82F6_3B78
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// TensorFlow's `crc32c::Mask`, written as it does (not as a rotation).
#[allow(clippy::manual_rotate)]
fn masked(data: &[u8]) -> u32 {
    let c = crc32c(data);
    ((c >> 15) | (c << 17)).wrapping_add(0xa282_ead8)
}

/// The records of a TFRecord file, checking both CRCs of each.
fn records(bytes: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        let len_bytes = &bytes[at..at + 8];
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
        assert_eq!(crc, masked(len_bytes), "length CRC of the record at {at}");
        let data = &bytes[at + 12..at + 12 + len];
        let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
        assert_eq!(crc, masked(data), "data CRC of the record at {at}");
        out.push(data);
        at += 16 + len;
    }
    out
}

/// A protobuf field: number and value.
#[derive(Debug)]
enum Field<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
}

fn varint(b: &[u8], at: &mut usize) -> u64 {
    let mut v = 0u64;
    let mut shift = 0;
    loop {
        let x = b[*at];
        *at += 1;
        v |= ((x & 0x7f) as u64) << shift;
        if x & 0x80 == 0 {
            return v;
        }
        shift += 7;
    }
}

fn fields(b: &[u8]) -> Vec<(u64, Field<'_>)> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < b.len() {
        let key = varint(b, &mut at);
        let f = match key & 7 {
            0 => Field::Varint(varint(b, &mut at)),
            1 => {
                let v = b[at..at + 8].try_into().unwrap();
                at += 8;
                Field::Fixed64(v)
            }
            2 => {
                let n = varint(b, &mut at) as usize;
                let v = &b[at..at + n];
                at += n;
                Field::Bytes(v)
            }
            5 => {
                let v = b[at..at + 4].try_into().unwrap();
                at += 4;
                Field::Fixed32(v)
            }
            w => panic!("wire type {w}"),
        };
        out.push((key >> 3, f));
    }
    out
}

/// An `Event` read back: step, file_version, and the (tag, simple_value) of its summary.
#[derive(Debug, Default)]
struct Ev {
    wall_time: f64,
    step: i64,
    file_version: Option<String>,
    values: Vec<(String, f32)>,
}

fn event(data: &[u8]) -> Ev {
    let mut ev = Ev::default();
    for (n, f) in fields(data) {
        match (n, f) {
            (1, Field::Fixed64(b)) => ev.wall_time = f64::from_le_bytes(b),
            (2, Field::Varint(v)) => ev.step = v as i64,
            (3, Field::Bytes(b)) => ev.file_version = Some(String::from_utf8(b.to_vec()).unwrap()),
            (5, Field::Bytes(summary)) => {
                for (n, f) in fields(summary) {
                    let (1, Field::Bytes(value)) = (n, f) else {
                        panic!("Summary field {n}");
                    };
                    let (mut tag, mut x) = (None, None);
                    for (n, f) in fields(value) {
                        match (n, f) {
                            (1, Field::Bytes(b)) => {
                                tag = Some(String::from_utf8(b.to_vec()).unwrap())
                            }
                            (2, Field::Fixed32(b)) => x = Some(f32::from_le_bytes(b)),
                            (n, f) => panic!("Summary.Value field {n}: {f:?}"),
                        }
                    }
                    ev.values
                        .push((tag.expect("tag"), x.expect("simple_value")));
                }
            }
            (n, f) => panic!("Event field {n}: {f:?}"),
        }
    }
    ev
}

fn event_files(run: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(run.join("tensorboard"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

/// What the events must hold, from metrics.jsonl: per line (step = iter) every number by its
/// JSON path, in line order.
fn expected(run: &Path) -> Vec<(i64, Vec<(String, f32)>)> {
    fn walk(p: &str, v: &serde_json::Value, out: &mut Vec<(String, f32)>) {
        if let Some(x) = v.as_f64() {
            out.push((p.to_string(), x as f32));
        } else if let Some(m) = v.as_object() {
            for (k, x) in m {
                walk(&format!("{p}/{k}"), x, out);
            }
        }
    }
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let mut vals = Vec::new();
            for (k, x) in v.as_object().unwrap() {
                if k != "iter" {
                    walk(k, x, &mut vals);
                }
            }
            (v["iter"].as_i64().unwrap(), vals)
        })
        .collect()
}

fn check_events(run: &Path) -> Vec<Ev> {
    let files = event_files(run);
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0].file_name().unwrap().to_string_lossy().to_string();
    assert!(name.starts_with("events.out.tfevents."), "{name}");
    let bytes = std::fs::read(&files[0]).unwrap();
    let evs: Vec<Ev> = records(&bytes).into_iter().map(event).collect();
    assert_eq!(evs[0].file_version.as_deref(), Some("brain.Event:2"));
    let got: Vec<(i64, Vec<(String, f32)>)> = evs[1..]
        .iter()
        .map(|e| (e.step, e.values.clone()))
        .collect();
    let want = expected(run);
    assert_eq!(got, want);
    evs
}

#[test]
fn events_hold_the_scalars_of_metrics_jsonl() {
    let _g = serial();
    let tmp = tempfile::tempdir().unwrap();
    let root = world(tmp.path());
    let runs = tmp.path().join("runs");
    let cfg = config(&root, &runs, true);
    train::run(&cfg, &stop_after(3)).unwrap();
    let evs = check_events(&cfg.run_dir());
    // 3 training lines and the evaluation at 2
    assert_eq!(evs.len(), 1 + 4);
    let tags: Vec<&str> = evs[1].values.iter().map(|v| v.0.as_str()).collect();
    assert!(
        tags.contains(&"loss") && tags.contains(&"grad_norm"),
        "{tags:?}"
    );
    let eval = evs
        .iter()
        .find(|e| e.values.iter().any(|v| v.0.starts_with("eval/")))
        .unwrap();
    assert_eq!(eval.step, 2);
    assert!(
        eval.values.iter().any(|v| v.0 == "eval/val_unseen/r2r/SR"),
        "{:?}",
        eval.values
    );
    assert!(evs.iter().all(|e| e.wall_time > 1.0e9));

    // a line logged after the checkpoint at 3 (as by a process killed before its next
    // checkpoint): the resume drops it from metrics.jsonl, and the events follow
    let metrics = cfg.run_dir().join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&metrics).unwrap();
    text.push_str("{\"iter\":99,\"loss\":7.0}\n");
    std::fs::write(&metrics, text).unwrap();
    // resumed from the checkpoint at 3: one event file, again equal to metrics.jsonl, each
    // step's training line once
    train::run(&cfg, &resume()).unwrap();
    let evs = check_events(&cfg.run_dir());
    let train_steps: Vec<i64> = evs
        .iter()
        .filter(|e| e.values.iter().any(|v| v.0 == "loss"))
        .map(|e| e.step)
        .collect();
    assert_eq!(train_steps, [1, 2, 3, 4]);

    // off by default: no event directory
    let mut off = config(&root, &runs, false);
    off.name = "off".into();
    off.train.iterations = 1;
    train::run(&off, &Default::default()).unwrap();
    assert!(!off.run_dir().join("tensorboard").exists());
}
