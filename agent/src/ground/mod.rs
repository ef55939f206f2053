//! The differential-drive ground robot's onboard stack.
