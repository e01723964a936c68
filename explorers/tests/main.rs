//! psearch-explorers's integration tests in one binary (one link for the crate, not one per file).
mod it {
    mod cma_es;
    mod eigen_explorer;
    mod explorer_statistics;
    mod lower_bound_invariants;
    mod pi_bb_covariance;
}
