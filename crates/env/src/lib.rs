//! Simulator-free discrete VLN environment: candidates, observations, obstructed episodes.
