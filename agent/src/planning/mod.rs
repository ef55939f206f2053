//! Trajectory planning in the flat outputs.
