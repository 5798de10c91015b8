//! Turntable commands from Zenoh (`tilt3d/<robot>/turntable/command`),
//! served through the group's own command service, so a remote command
//! meets the same limits and refusals as a local one: the bridge decides
//! nothing, the turntable controller does.
//!
//! A query carries one `TurntableCommand` (encoding as every stream,
//! [`crate::wire`]); the reply is the controller's `TurntableReply`, or a
//! Zenoh error reply naming what was wrong with the query (wrong type or
//! size, no controller, no answer in time). Queries wait in a bounded ring
//! for the loop's next wake-up (≤ 40 ms): a flood beyond it pushes the
//! oldest out, and their senders get no reply (Zenoh ends a dropped query
//! with an empty answer), while Zenoh's own threads never block on us.

use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use tilt3d_common::ipc::{Ipc, Svc};
use tilt3d_shared_types::{TurntableCommand, TurntableReply, services};
use zenoh::Wait as _;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::query::{Query, Queryable};

use crate::error::BridgeError;
use crate::wire;

/// How long a remote command waits for the controller's reply.
pub const REPLY_TIMEOUT: Duration = Duration::from_secs(2);
/// Queries queued between two wake-ups of the loop.
pub const QUERY_QUEUE: usize = 16;

type Pending = PendingResponse<Svc, TurntableCommand, (), TurntableReply, ()>;

/// The queryable and the iceoryx2 client behind it.
pub struct CommandServer {
    queryable: Queryable<RingChannelHandler<Query>>,
    client: Client<Svc, TurntableCommand, (), TurntableReply, ()>,
    in_flight: Vec<(Query, Pending, Instant)>,
    reply_encoding: Encoding,
    served: u64,
    refused: u64,
    bad: u64,
}

impl CommandServer {
    pub fn new(ipc: &Ipc, session: &zenoh::Session, robot: &str) -> Result<Self, BridgeError> {
        let key = wire::command_key(robot);
        let client = ipc
            .request_response::<TurntableCommand, TurntableReply>(services::TURNTABLE_COMMAND)?
            .client_builder()
            .create()
            .map_err(|e| BridgeError::Declare {
                what: "iceoryx2 command client",
                key: services::TURNTABLE_COMMAND.into(),
                detail: format!("{e:?}"),
            })?;
        let queryable = session
            .declare_queryable(key.clone())
            .with(RingChannel::new(QUERY_QUEUE))
            .wait()
            .map_err(|e| BridgeError::Declare { what: "queryable", key: key.clone(), detail: e.to_string() })?;
        tracing::warn!(key, "turntable commands from Zenoh are served (bridge.commands = true)");
        Ok(Self {
            queryable,
            client,
            in_flight: Vec::with_capacity(QUERY_QUEUE),
            reply_encoding: Encoding::from(wire::encoding_of::<TurntableReply>()),
            served: 0,
            refused: 0,
            bad: 0,
        })
    }

    /// (served, refused by the controller, bad or unanswered queries).
    pub fn counts(&self) -> (u64, u64, u64) {
        (self.served, self.refused, self.bad)
    }

    /// Takes new queries, passes them on, answers the ones the controller answered.
    pub fn serve(&mut self) {
        while let Ok(Some(query)) = self.queryable.try_recv() {
            self.take(query);
        }
        let mut i = 0;
        while i < self.in_flight.len() {
            let (_, pending, since) = &self.in_flight[i];
            let answer = match pending.receive() {
                Ok(Some(r)) => Some(Ok(*r.payload())),
                Ok(None) if since.elapsed() > REPLY_TIMEOUT => Some(Err("the turntable controller did not answer")),
                Ok(None) => None,
                Err(_) => Some(Err("the turntable controller's reply was lost")),
            };
            let Some(answer) = answer else {
                i += 1;
                continue;
            };
            let (query, _, _) = self.in_flight.swap_remove(i);
            match answer {
                Ok(reply) => {
                    if reply.accepted == 1 {
                        self.served += 1;
                    } else {
                        self.refused += 1;
                    }
                    let bytes = ZBytes::from(bytemuck::bytes_of(&reply));
                    if let Err(e) =
                        query.reply(query.key_expr().clone(), bytes).encoding(self.reply_encoding.clone()).wait()
                    {
                        tracing::warn!(error = %e, "cannot send a command reply");
                    }
                }
                Err(why) => self.refuse(&query, why),
            }
        }
    }

    fn take(&mut self, query: Query) {
        let encoding = query.encoding().map(|e| e.to_string()).unwrap_or_default();
        let payload = query.payload().map(|p| p.to_bytes());
        let cmd = match wire::decode::<TurntableCommand>(&encoding, payload.as_deref().unwrap_or_default()) {
            Ok(c) => c,
            Err(e) => return self.refuse(&query, &format!("not a turntable command: {e}")),
        };
        if self.in_flight.len() >= QUERY_QUEUE {
            return self.refuse(&query, "too many commands in flight");
        }
        match self.client.send_copy(cmd) {
            Ok(pending) => self.in_flight.push((query, pending, Instant::now())),
            Err(e) => self.refuse(&query, &format!("no turntable controller to pass the command to: {e:?}")),
        }
    }

    fn refuse(&mut self, query: &Query, why: &str) {
        self.bad += 1;
        tracing::info!(why, "command query refused");
        if let Err(e) = query.reply_err(ZBytes::from(why)).wait() {
            tracing::debug!(error = %e, "cannot send an error reply");
        }
    }
}
