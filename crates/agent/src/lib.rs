//! The DUET navigation agent: graph map, rollout, teacher, ObVLN curriculum and virtual nodes.
