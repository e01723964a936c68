//! psearch's integration tests in one binary (one link for the crate, not one per file).
mod it {
    pub mod cli;
    pub mod cma_es;
    pub mod combinations;
    pub mod config_fuzz;
    pub mod configs;
    pub mod corpus;
    pub mod episodic;
    pub mod eval;
    pub mod external;
    pub mod faults;
    pub mod iiwa_faults_cli;
    pub mod iiwa_sim_cli;
    pub mod registry;
    pub mod render;
    pub mod reproducibility;
    pub mod resume;
    pub mod slurm;
    pub mod smooth_learning;
    pub mod within_limits;
}

/// psearch's component types and the test types the suite's files define.
fn registry() -> psearch::Registry {
    psearch::registry()
        .with(it::episodic::register)
        .with(it::external::register)
        .with(it::faults::register)
        .with(it::within_limits::register)
}
