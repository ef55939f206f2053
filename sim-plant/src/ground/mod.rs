//! Differential-drive robots, their DC motors, encoders and laser tower.
//!
//! Pure models (no I/O, no clocks): time and the step `dt` are passed in.
//! * [`dc_motor`] — brushed DC motor + gearhead (report §3).
//! * [`diff_drive`] — the robot: wheel dynamics, slip, encoders, contacts.
//! * [`laser_tower`] — rotating laser tower and beacon edges (report §4.2).
//! * [`arena`] — the Eurobot table, beacons, targets, base, scripted opponent.

pub mod arena;
pub mod dc_motor;
pub mod diff_drive;
pub mod laser_tower;
