//! What every layer of tsm-rt agrees on and nothing else: the joint count `N` and its one
//! dispatch ([`with_dof!`]), the names of the two laws, the wait strategies, and the exit
//! codes. No iceoryx2, no dynamics: the wire, the model and the runtime all stand on it.

#![warn(missing_docs)]

pub mod dof;
pub mod exit;
pub mod law_id;
pub mod wait_kind;

pub use exit::Exit;
pub use law_id::LawId;
pub use wait_kind::WaitKind;
