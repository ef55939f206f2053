//! Controllers and motor allocation.
