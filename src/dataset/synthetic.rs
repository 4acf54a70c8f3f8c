//! Synthetic dataset generator (SPEC §6). (Stub: filled in by the dataset work.)
