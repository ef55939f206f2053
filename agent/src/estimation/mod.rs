//! State estimators.
