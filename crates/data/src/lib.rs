//! Annotations (R2R, R2R-UNO block lists, PREVALENT) and their `_enc.json` encoder, tokenizer,
//! feature stores.

pub mod annotations;
pub mod encode;
pub mod features;
pub mod tokenizer;
