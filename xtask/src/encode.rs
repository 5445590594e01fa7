//! `cargo xtask encode`: add `instr_encodings` to an R2R-format or PREVALENT-style annotation file
//! (what the official `_enc.json` files hold; `obvln_data::encode`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use obvln_data::encode::encode_file;
use obvln_data::tokenizer::BertTokenizer;

#[derive(Args, Debug)]
pub struct EncodeArgs {
    /// R2R-format annotation file (R2R_<split>.json, or a PREVALENT-style augmentation file).
    #[arg(long = "in", value_name = "FILE")]
    pub input: PathBuf,
    /// Output file (R2R_<split>_enc.json), written atomically; may be the input file.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// BERT tokenizer.json (default: $VLN_DATA_DIR/tokenizer/tokenizer.json, bert-base-uncased).
    #[arg(long, value_name = "FILE")]
    pub tokenizer: Option<PathBuf>,
    /// Cut longer encodings to N ids keeping the [SEP] ([CLS] + tokens[:N-2] + [SEP]); default:
    /// whole, as the official files (the loaders slice to max_instr_len themselves).
    #[arg(long, value_name = "N")]
    pub max_len: Option<usize>,
}

pub fn run(args: EncodeArgs) -> anyhow::Result<()> {
    let tokenizer_file = match args.tokenizer {
        Some(f) => f,
        None => obvln_io::data_dir()
            .with_context(|| {
                format!(
                    "no tokenizer: pass --tokenizer or set {} (its tokenizer/tokenizer.json is used)",
                    obvln_io::DATA_DIR_ENV
                )
            })?
            .join("tokenizer")
            .join("tokenizer.json"),
    };
    let tokenizer = BertTokenizer::from_file(&tokenizer_file)?;
    let summary = encode_file(&args.input, &args.out, &tokenizer, args.max_len)
        .with_context(|| format!("encoding {}", args.input.display()))?;
    println!(
        "wrote {}: {} paths, {} instructions encoded with {} (longest {} ids{}{})",
        args.out.display(),
        summary.paths,
        summary.instructions,
        tokenizer_file.display(),
        summary.longest,
        match args.max_len {
            Some(n) => format!(", {} cut to {n}", summary.truncated),
            None => String::new(),
        },
        if summary.replaced > 0 {
            format!(", {} paths' instr_encodings replaced", summary.replaced)
        } else {
            String::new()
        },
    );
    Ok(())
}
