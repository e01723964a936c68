//! psearch-tasks's integration tests in one binary (one link for the crate, not one per file).
mod it {
    mod bad_input;
    mod ball_in_cup;
    mod ball_in_cup_configs;
    mod ball_in_cup_render;
}

/// Every component type these tests load: the shipped ones of the crates
/// a ball-in-cup experiment names.
fn registry() -> psearch_core::Registry {
    psearch_core::Registry::new()
        .with(psearch_policies::register)
        .with(psearch_explorers::register)
        .with(psearch_updaters::register)
        .with(psearch_tasks::register)
}
