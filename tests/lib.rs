//! deckwatch's workspace-level end-to-end tests (`e2e.rs`): recorded
//! streams replayed by real `deckwatch-node` processes, over real Zenoh on
//! loopback, into a real `deckwatch-aggregator`, scored against ground
//! truth. The binaries are the workspace's own: `cargo test --workspace`
//! builds them first (a lone `cargo test -p deckwatch-e2e` builds any that
//! are missing).
