//! Differential-drive robots, their DC motors, encoders and laser tower.
