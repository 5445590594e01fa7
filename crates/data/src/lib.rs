//! Annotations (R2R, R2R-UNO block lists, PREVALENT), tokenizer, feature stores.

pub mod annotations;
pub mod features;
pub mod tokenizer;
