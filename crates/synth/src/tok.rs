//! The synthetic world's tokenizer: BERT WordPiece over exactly the words the templates emit.

use std::path::Path;

use obvln_data::tokenizer::BertTokenizer;

use crate::SynthError;

/// The tokenizer for `vocab` (special tokens first, as [`crate::vocab::vocabulary`] returns).
pub fn tokenizer(vocab: &[String]) -> Result<BertTokenizer, SynthError> {
    let words: Vec<&str> = vocab
        .iter()
        .map(String::as_str)
        .filter(|w| !crate::vocab::SPECIAL_TOKENS.contains(w))
        .collect();
    BertTokenizer::from_vocab(&words).map_err(|e| SynthError::Output {
        path: "tokenizer.json".into(),
        problem: e.to_string(),
    })
}

/// Writes `tokenizer.json` and `vocab.txt` (one token per line, id order) into `dir`.
pub fn write_tokenizer(dir: &Path, vocab: &[String]) -> Result<(), SynthError> {
    let tok = tokenizer(vocab)?;
    let path = dir.join("tokenizer.json");
    tok.save(&path).map_err(|e| SynthError::Output {
        path: path.clone(),
        problem: e.to_string(),
    })?;
    let mut text = vocab.join("\n");
    text.push('\n');
    obvln_io::atomic_write_bytes(&dir.join("vocab.txt"), text.as_bytes())?;
    Ok(())
}
