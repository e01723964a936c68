//! psearch-updaters's integration tests in one binary (one link for the crate, not one per file).
mod it {
    mod pi2_invariants;
    mod power_invariants;
}
