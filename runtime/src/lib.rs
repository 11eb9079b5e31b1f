//! What a tsm-rt process needs to run beside its peers: the clock and the wait strategies,
//! core pinning, SCHED_FIFO and mlockall ([`rt`]); the children's shared start-up and
//! lifecycle ([`child`]); SIGINT/SIGTERM as a flag ([`signals`]); the counting allocator
//! ([`alloc_count`]); the pre-loaning publisher of the hot path ([`preloan`]); latency
//! histograms and their percentiles ([`stats`]); and the facts of the host a real-time run
//! depends on ([`machine`]).

#![warn(missing_docs)]

pub mod alloc_count;
pub mod child;
pub mod machine;
pub mod preloan;
pub mod rt;
pub mod signals;
pub mod stats;
