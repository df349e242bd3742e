//! The pipeline's tests, one module per subject, in one test binary (one link instead of
//! ten: the fresh-clone build is what the README's second command pays for).

mod barriers;
mod decode_pointcloud2;
mod endpoints;
mod exact_edges;
mod fault_matrix;
mod field_recordings;
mod fuzz_regressions;
mod hard_maps;
mod ingest;
mod live;
mod perception;
mod planning;
mod refit;
mod simulator;
