//! What a rogue process of the same user can do to a run through iceoryx2,
//! as code, so that the end-to-end tests reproduce the threat model's cases
//! with a real process (`tests/src/bin/`) instead of describing them. Nothing
//! in the swarm itself uses this module.

use iceoryx2::port::publisher::Publisher;
use swarm_common::AgentId;

use crate::error::CreateError;
use crate::names;
use crate::services::{Ctx, Ipc};
use crate::wire::InboxHeader;

/// Every free publisher slot of one agent's inbox, held by a foreign node:
/// while it lives, no other process can open a publisher into that inbox.
pub struct InboxSquatter {
    // Dropped before the node that owns them.
    publishers: Vec<Publisher<Ipc, [f64], InboxHeader>>,
    _ctx: Ctx,
}

impl InboxSquatter {
    /// Joins `run` (agent list `ids`) as node `node` and opens publishers
    /// into `victim`'s inbox until iceoryx2 refuses one. Fails if not even
    /// one could be opened.
    pub fn occupy(
        run: &crate::RunId,
        ids: &[AgentId],
        victim: AgentId,
        node: &str,
    ) -> Result<Self, CreateError> {
        let ctx = Ctx::<Ipc>::new(run, node.to_string(), ids)?;
        let service = ctx.inbox(victim)?;
        let name = names::inbox(run, victim);
        let mut publishers = Vec::new();
        loop {
            match ctx.slice_publisher(&service, &name, ctx.n(), None) {
                Ok(p) => publishers.push(p),
                Err(e) if publishers.is_empty() => return Err(e),
                Err(_) => break,
            }
        }
        Ok(Self {
            publishers,
            _ctx: ctx,
        })
    }

    /// How many publisher slots it holds.
    pub fn taken(&self) -> usize {
        self.publishers.len()
    }
}
