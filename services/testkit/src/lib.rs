//! What the tests and benchmarks of several crates would otherwise each copy: the seed
//! paper's DENSO VM-60B1 chain and the MicroScribe-3DX nominal chain, fuzz corpora read and mutated by regular tests, written once and
//! independently of `config/dynreg.toml` (a test that compares the configuration with them
//! catches an edited table), this thread's CPU clock as a criterion measurement, and a
//! counting allocator for the no-allocation tests.
//!
//! A dev-dependency only (`publish = false`).

pub mod alloc;
pub mod chains;
pub mod corpus;
pub mod cpu;
