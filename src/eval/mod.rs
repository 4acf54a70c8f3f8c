//! Evaluation: error metrics and the paper's tables. (Stub.)
