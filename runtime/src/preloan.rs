//! A publisher that keeps its next sample loaned ahead of time, as iceoryx2's own
//! publish-subscribe benchmark does: the loan (finding a free chunk in the data segment) is
//! taken off the critical path, so that a send on the hot path is only the write in place and
//! the delivery.
//!
//! Measured on the 2-vCPU VM (docs/HOST_DISTURBANCES.md, section 2): loaning before the wait
//! saved 0.15–0.28 µs per round trip against `send_copy` inside it. The hot paths (the
//! plant's state, the controller's torque) and the bench's transport floor and paced pair
//! use it; everything off the hot path keeps `send_copy`.
//!
//! Holds one loaned sample at a time, i.e. one of the publisher's `max_loaned_samples` (2 by
//! default); a `send_copy` beside it on the same publisher takes the other.

use core::fmt::Debug;
use core::mem::MaybeUninit;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::SendError;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use tsm_wire::stack::Ipc;

/// A publisher and its next sample, loaned ahead.
pub struct Preloaned<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<Ipc, T, ()>,
    next: Option<SampleMutUninit<Ipc, MaybeUninit<T>, ()>>,
}

impl<T: Debug + ZeroCopySend + 'static> Preloaned<T> {
    /// Wraps `publisher` and loans its first sample (if the loan fails now, the first
    /// [`send`](Self::send) loans again and reports why).
    pub fn new(publisher: Publisher<Ipc, T, ()>) -> Self {
        let next = publisher.loan_uninit().ok();
        Self { publisher, next }
    }

    /// Writes `value` into the sample loaned ahead (or, if there is none, a fresh loan) and
    /// sends it. The next sample is not loaned here: call [`reload`](Self::reload) once the
    /// tick's latency-critical work is done. Returns the number of subscribers reached.
    #[inline]
    pub fn send(&mut self, value: T) -> Result<usize, SendError> {
        let sample = match self.next.take() {
            Some(s) => s,
            None => self.publisher.loan_uninit()?,
        };
        sample.write_payload(value).send()
    }

    /// Loans the next sample if none is held (after a send, off the critical path). A failed
    /// loan is retried by the next send, which then reports it.
    #[inline]
    pub fn reload(&mut self) {
        if self.next.is_none() {
            self.next = self.publisher.loan_uninit().ok();
        }
    }

    /// [`send`](Self::send) then [`reload`](Self::reload), where nothing waits on the send.
    #[inline]
    pub fn send_and_reload(&mut self, value: T) -> Result<usize, SendError> {
        let r = self.send(value);
        self.reload();
        r
    }

    /// The publisher, for sends off the hot path (`send_copy`).
    pub fn publisher(&self) -> &Publisher<Ipc, T, ()> {
        &self.publisher
    }

    /// Whether a sample is loaned ahead.
    pub fn is_loaded(&self) -> bool {
        self.next.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::*;
    use tsm_wire::ipc::TorqueSample;

    /// Every value sent through the loaned-ahead sample arrives whole and in order, the next
    /// sample is loaned only on `reload`, and a send without one still works.
    #[test]
    fn preloaned_sends_arrive_in_order() {
        let stack = format!("test-preloan-{}", std::process::id());
        let node = tsm_wire::stack::create_node(&stack, "test").unwrap();
        let name = format!("tsm-rt/{stack}/torque");
        let svc = node
            .service_builder(&ServiceName::new(&name).unwrap())
            .publish_subscribe::<TorqueSample<2>>()
            .subscriber_max_buffer_size(8)
            .create()
            .unwrap();
        let sub = svc.subscriber_builder().create().unwrap();
        let mut p = Preloaned::new(svc.publisher_builder().create().unwrap());
        assert!(p.is_loaded());
        for k in 0..5u64 {
            let t = TorqueSample::<2> { tick: k, u: [k as f64, -(k as f64)], ..TorqueSample::default() };
            assert_eq!(p.send(t).unwrap(), 1);
            assert!(!p.is_loaded(), "send does not loan the next");
            if k != 2 {
                p.reload();
                assert!(p.is_loaded());
            }
        }
        p.publisher().send_copy(TorqueSample { tick: 99, ..TorqueSample::default() }).unwrap();
        let got: Vec<(u64, [f64; 2])> = std::iter::from_fn(|| sub.receive().unwrap().map(|s| (s.tick, s.u))).collect();
        assert_eq!(
            got,
            vec![
                (0, [0.0, -0.0]),
                (1, [1.0, -1.0]),
                (2, [2.0, -2.0]),
                (3, [3.0, -3.0]),
                (4, [4.0, -4.0]),
                (99, [0.0, 0.0])
            ]
        );
    }
}
