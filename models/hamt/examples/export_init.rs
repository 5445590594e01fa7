//! Writes a seeded, freshly initialised HAMT (NavCMT + critic) in the official fine-tuned layout
//! (`vln_bert.*`, `state2value.*`), e.g. to check that the official code loads an export strictly:
//!
//! `cargo run -p obvln-hamt --example export_init -- CONFIG.json SEED OUT.safetensors`

use std::path::PathBuf;

use burn::tensor::Device;
use obvln_hamt::HamtConfig;
use obvln_hamt::weights::export_official;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, seed, out] = args.as_slice() else {
        return Err("usage: export_init CONFIG.json SEED OUT.safetensors".into());
    };
    let c = HamtConfig::from_json_file(&PathBuf::from(config))?;
    let seed: u64 = seed.parse().map_err(|e| format!("SEED {seed:?}: {e}"))?;
    let device = Device::flex();
    device.seed(seed);
    let model = c.init(&device);
    let critic = c.init_critic(&device);
    export_official(&model, Some(&critic), &PathBuf::from(out))?;
    println!("wrote {out}");
    Ok(())
}
