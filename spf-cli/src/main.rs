//! `spf`: the command line of the Semantic Pointcloud Filter.
fn main() {}
