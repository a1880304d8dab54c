//! Cross-crate integration tests of spf live in `tests/tests/*.rs`: a simulated recording goes
//! through the recorder, the reader and label generation, and the results are checked against
//! the simulator's ground truth.
