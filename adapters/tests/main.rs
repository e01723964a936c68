//! psearch-adapters's integration tests in one binary (one link for the crate, not one per file).
mod common;
mod it {
    mod iiwa_config;
    mod iiwa_kst_server;
    mod iiwa_protocol;
    mod iiwa_virtual;
    mod iiwa_wire_proptest;
    #[cfg(feature = "ball-in-cup-camera")]
    mod virtual_camera;
}

/// Every component type these tests load.
fn registry() -> psearch_core::Registry {
    let registry = psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_adapters::register);
    #[cfg(feature = "ball-in-cup-camera")]
    let registry = registry.with(psearch_tasks::register);
    registry
}
