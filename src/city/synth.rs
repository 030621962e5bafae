//! Synthetic cities (placeholder: being written).
