//! R2R-UNO obstructed path-set generation (Block-1/2/3).
