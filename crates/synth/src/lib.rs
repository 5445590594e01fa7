//! Synthetic world generator: procedural buildings, object-based view features, templated instructions.
