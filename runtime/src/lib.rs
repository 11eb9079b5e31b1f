//! What a tsm-rt process needs to run beside its peers: the clock and the wait strategies,
//! core pinning, SCHED_FIFO and mlockall ([`rt`]); the children's shared start-up and
//! lifecycle ([`child`]); SIGINT/SIGTERM as a flag ([`signals`]); the counting allocator
//! ([`alloc_count`]); and the pre-loaning publisher of the hot path ([`preloan`]).

#![warn(missing_docs)]

pub mod alloc_count;
pub mod child;
pub mod preloan;
pub mod rt;
pub mod signals;
