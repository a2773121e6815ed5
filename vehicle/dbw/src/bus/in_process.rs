//! A broadcast CAN bus inside one process: each node has a queue; a frame
//! sent by one node is appended to every other node's queue, in send order.
//! Deterministic and thread-safe, with no threads of its own.
use super::{BusError, CanBus};
use crate::CanFrame;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Default)]
struct Shared {
    queues: Vec<VecDeque<CanFrame>>,
}

/// The bus itself; [`node`](Self::node) attaches a node.
#[derive(Debug, Clone, Default)]
pub struct InProcessHub {
    inner: Arc<(Mutex<Shared>, Condvar)>,
}

/// One node on an [`InProcessHub`].
#[derive(Debug)]
pub struct InProcessBus {
    hub: InProcessHub,
    index: usize,
    name: String,
}

impl InProcessHub {
    /// A new, empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    /// Attaches a node named `name`; it receives frames sent after this call.
    pub fn node(&self, name: &str) -> InProcessBus {
        let mut s = tandem_common::sync::lock(&self.inner.0);
        s.queues.push(VecDeque::new());
        InProcessBus {
            hub: self.clone(),
            index: s.queues.len() - 1,
            name: format!("in-process:{name}"),
        }
    }
}

impl CanBus for InProcessBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        let (lock, cv) = &*self.hub.inner;
        let mut s = tandem_common::sync::lock(lock);
        for (i, q) in s.queues.iter_mut().enumerate() {
            if i != self.index {
                q.push_back(*frame);
            }
        }
        cv.notify_all();
        Ok(())
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, BusError> {
        let (lock, cv) = &*self.hub.inner;
        let deadline = Instant::now() + timeout;
        let mut s = tandem_common::sync::lock(lock);
        loop {
            if let Some(f) = s.queues[self.index].pop_front() {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            s = cv.wait_timeout(s, deadline - now).unwrap_or_else(|p| p.into_inner()).0;
        }
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_reaches_every_other_node_in_order() {
        let hub = InProcessHub::new();
        let (mut a, mut b, mut c) = (hub.node("a"), hub.node("b"), hub.node("c"));
        let f1 = CanFrame::new(0x100, false, &[1]).unwrap();
        let f2 = CanFrame::new(0x101, false, &[2, 3]).unwrap();
        a.send(&f1).unwrap();
        b.send(&f2).unwrap();
        assert_eq!(a.try_recv().unwrap(), Some(f2));
        assert_eq!(b.try_recv().unwrap(), Some(f1));
        assert_eq!(c.try_recv().unwrap(), Some(f1));
        assert_eq!(c.try_recv().unwrap(), Some(f2));
        assert_eq!(c.try_recv().unwrap(), None);
        assert_eq!(a.try_recv().unwrap(), None, "no echo to the sender");
    }

    #[test]
    fn receive_waits_for_another_thread() {
        let hub = InProcessHub::new();
        let mut rx = hub.node("rx");
        let mut tx = hub.node("tx");
        let t = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            tx.send(&CanFrame::new(0x7, false, &[]).unwrap()).unwrap();
        });
        let got = rx.recv_timeout(Duration::from_secs(5)).unwrap();
        assert_eq!(got.map(|f| f.id), Some(0x7));
        t.join().unwrap();
    }
}
