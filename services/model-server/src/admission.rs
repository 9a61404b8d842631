//! Admission and turn-taking of rollout queries, without I/O: which queries the server takes,
//! which it refuses at once, and which it serves together in the next batch.
//!
//! - Each client (the querying session's id) may have [`AdmissionConfig::per_client`] queries
//!   queued; one more is refused at once, so a client that floods the server waits on itself.
//! - All queued queries together hold at most [`AdmissionConfig::queued_sample_steps`] sample-steps
//!   (K × T): the queue's memory is bounded whatever arrives.
//! - A batch takes the front query of each client, up to [`AdmissionConfig::batch_sample_steps`],
//!   in the order the fronts became ready: a query that reaches the front of its client's queue
//!   (it arrives at an empty one, or its client's query before it was served) takes a ticket, and
//!   a client served in a batch takes its next ticket only when the next batch is drawn, after
//!   every query that arrived while that batch was computed. So a flood from one client delays
//!   another client's query by at most the batch in flight, and nobody waits for long.
//! - A query still queued when its client has given up (its budget has passed) is dropped
//!   without being computed.

use std::collections::VecDeque;
use std::fmt;
use std::time::{Duration, Instant};

/// Limits of the queue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmissionConfig {
    /// Queries one client may have queued (not yet in a batch).
    pub per_client: usize,
    /// Sample-steps (K × T) all queued queries may hold together.
    pub queued_sample_steps: u64,
    /// Sample-steps one batch may hold (a batch always takes at least one query).
    pub batch_sample_steps: u64,
    /// Clients that may have queries queued at once.
    pub max_clients: usize,
}

impl Default for AdmissionConfig {
    fn default() -> Self {
        AdmissionConfig {
            // A controller has one query in flight per cycle; two leave room for one that its
            // client gave up on and that is still queued.
            per_client: 2,
            // Eight of the largest queries (2048 x 50): a few MB of controls.
            queued_sample_steps: 8 * crate::MAX_SAMPLE_STEPS,
            // Four controllers at K = 512, T = 40 in one batch (the cross-client batch), or one
            // of the largest queries.
            batch_sample_steps: 2 * crate::MAX_SAMPLE_STEPS,
            max_clients: 64,
        }
    }
}

/// A query waiting for its batch.
#[derive(Debug)]
pub struct Pending<T> {
    /// What is served (the query and its reply channel).
    pub item: T,
    /// Who asked.
    pub client: String,
    /// Its K × T.
    pub sample_steps: u64,
    /// When it arrived.
    pub arrived: Instant,
    /// How long its client waits for the reply (`None`: no limit).
    pub budget: Option<Duration>,
    /// The server's compute clock when it arrived (µs the server had spent computing queries):
    /// how far the clock moves until its turn is its wait behind other queries.
    pub work_at_arrival_us: u64,
}

impl<T> Pending<T> {
    /// Time waited by `now`.
    pub fn waited(&self, now: Instant) -> Duration {
        now.saturating_duration_since(self.arrived)
    }

    /// Its client has given up by `now`.
    pub fn expired(&self, now: Instant) -> bool {
        self.budget.is_some_and(|b| self.waited(now) >= b)
    }
}

/// Why a query was refused at once.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// The client already has its share of queries queued.
    ClientFull {
        /// The client.
        client: String,
        /// Its limit.
        limit: usize,
    },
    /// The queue holds its budget of sample-steps.
    Busy {
        /// Sample-steps queued.
        queued: u64,
        /// The budget.
        budget: u64,
    },
    /// As many clients as allowed have queries queued.
    TooManyClients {
        /// The limit.
        limit: usize,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::ClientFull { client, limit } => write!(
                f,
                "busy: client {client:?} already has {limit} queries queued (its limit); \
                 wait for their replies"
            ),
            Refusal::Busy { queued, budget } => write!(
                f,
                "busy: {queued} sample-steps queued, the server's budget is {budget}"
            ),
            Refusal::TooManyClients { limit } => {
                write!(f, "busy: {limit} clients have queries queued (the limit)")
            }
        }
    }
}

/// The queries of one batch, and those dropped because their clients gave up.
#[derive(Debug)]
pub struct Batch<T> {
    /// To be served now, together.
    pub serve: Vec<Pending<T>>,
    /// Their clients gave up: answer without computing.
    pub expired: Vec<Pending<T>>,
}

/// Counts since the start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdmissionStats {
    /// Queries taken into the queue.
    pub admitted: u64,
    /// Queries refused at once.
    pub refused: u64,
    /// Queries dropped because their clients had given up.
    pub expired: u64,
    /// Batches handed out.
    pub batches: u64,
}

#[derive(Debug)]
struct ClientQueue<T> {
    client: String,
    pending: VecDeque<Pending<T>>,
    /// When its front became ready (the order of service).
    ticket: u64,
    /// Served in the last batch: takes a new ticket when the next batch is drawn.
    served: bool,
}

/// The queue: per-client admission and the order of service.
#[derive(Debug)]
pub struct Admission<T> {
    cfg: AdmissionConfig,
    clients: Vec<ClientQueue<T>>,
    queued_sample_steps: u64,
    next_ticket: u64,
    stats: AdmissionStats,
}

impl<T> Admission<T> {
    /// An empty queue with these limits.
    pub fn new(cfg: AdmissionConfig) -> Self {
        Admission {
            cfg,
            clients: Vec::new(),
            queued_sample_steps: 0,
            next_ticket: 0,
            stats: AdmissionStats::default(),
        }
    }

    /// Takes a query into the queue, or hands it back with the reason it is refused.
    pub fn admit(&mut self, p: Pending<T>) -> Result<(), Box<(Pending<T>, Refusal)>> {
        let refuse = |s: &mut Self, p, r| {
            s.stats.refused += 1;
            Err(Box::new((p, r)))
        };
        let index = self.clients.iter().position(|c| c.client == p.client);
        if let Some(i) = index {
            if self.clients[i].pending.len() >= self.cfg.per_client {
                let r = Refusal::ClientFull {
                    client: p.client.clone(),
                    limit: self.cfg.per_client,
                };
                return refuse(self, p, r);
            }
        } else if self.clients.len() >= self.cfg.max_clients {
            let r = Refusal::TooManyClients {
                limit: self.cfg.max_clients,
            };
            return refuse(self, p, r);
        }
        // An empty queue takes any one query the server accepts at all (its size is checked
        // against MAX_SAMPLE_STEPS before it gets here).
        if self.queued_sample_steps > 0
            && self.queued_sample_steps + p.sample_steps > self.cfg.queued_sample_steps
        {
            let r = Refusal::Busy {
                queued: self.queued_sample_steps,
                budget: self.cfg.queued_sample_steps,
            };
            return refuse(self, p, r);
        }
        self.queued_sample_steps += p.sample_steps;
        self.stats.admitted += 1;
        match index {
            Some(i) => self.clients[i].pending.push_back(p),
            None => {
                let ticket = self.take_ticket();
                self.clients.push(ClientQueue {
                    client: p.client.clone(),
                    pending: VecDeque::from([p]),
                    ticket,
                    served: false,
                })
            }
        }
        Ok(())
    }

    fn take_ticket(&mut self) -> u64 {
        self.next_ticket += 1;
        self.next_ticket
    }

    /// The next batch at `now`: the front query of each client in the order their fronts became
    /// ready, while the batch holds at most [`AdmissionConfig::batch_sample_steps`] (and at least
    /// one query); and every queued query whose client has given up. Empty when nothing is
    /// queued.
    pub fn next_batch(&mut self, now: Instant) -> Batch<T> {
        // Clients served in the batch before queue up behind everything that arrived meanwhile.
        for i in 0..self.clients.len() {
            if std::mem::take(&mut self.clients[i].served) {
                self.clients[i].ticket = self.take_ticket();
            }
        }
        let mut expired = Vec::new();
        for c in &mut self.clients {
            let (gone, kept): (VecDeque<_>, VecDeque<_>) =
                c.pending.drain(..).partition(|p| p.expired(now));
            c.pending = kept;
            expired.extend(gone);
        }
        self.stats.expired += expired.len() as u64;
        self.queued_sample_steps -= expired.iter().map(|p| p.sample_steps).sum::<u64>();
        self.clients.sort_by_key(|c| c.ticket);
        let mut serve = Vec::new();
        let mut steps = 0;
        for c in &mut self.clients {
            let Some(front) = c.pending.front() else {
                continue;
            };
            if !serve.is_empty() && steps + front.sample_steps > self.cfg.batch_sample_steps {
                break;
            }
            steps += front.sample_steps;
            c.served = true;
            serve.extend(c.pending.pop_front());
        }
        self.queued_sample_steps -= steps;
        self.clients.retain(|c| !c.pending.is_empty());
        if !serve.is_empty() {
            self.stats.batches += 1;
        }
        Batch { serve, expired }
    }

    /// Counts queries of a batch dropped because their clients gave up before their turn.
    pub fn count_expired(&mut self, n: u64) {
        self.stats.expired += n;
    }

    /// Queries queued.
    pub fn queued(&self) -> usize {
        self.clients.iter().map(|c| c.pending.len()).sum()
    }

    /// Sample-steps queued.
    pub fn queued_sample_steps(&self) -> u64 {
        self.queued_sample_steps
    }

    /// Counts since the start.
    pub fn stats(&self) -> AdmissionStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pending(client: &str, id: u32, steps: u64, at: Instant) -> Pending<u32> {
        Pending {
            item: id,
            client: client.into(),
            sample_steps: steps,
            arrived: at,
            budget: None,
            work_at_arrival_us: 0,
        }
    }

    fn served(b: &Batch<u32>) -> Vec<u32> {
        b.serve.iter().map(|p| p.item).collect()
    }

    #[test]
    fn a_flooding_client_is_refused_at_once_past_its_share() {
        let t = Instant::now();
        let mut q = Admission::new(AdmissionConfig::default());
        assert!(q.admit(pending("flood", 0, 100, t)).is_ok());
        assert!(q.admit(pending("flood", 1, 100, t)).is_ok());
        let refused = q.admit(pending("flood", 2, 100, t)).unwrap_err();
        assert_eq!(refused.0.item, 2);
        assert!(matches!(refused.1, Refusal::ClientFull { limit: 2, .. }));
        assert!(refused.1.to_string().contains("flood"));
        // Another client is not affected.
        assert!(q.admit(pending("ctl", 9, 100, t)).is_ok());
        assert_eq!(q.stats().refused, 1);
        assert_eq!(q.queued(), 3);
    }

    #[test]
    fn a_waiting_client_goes_before_one_served_in_the_batch_before() {
        let t = Instant::now();
        let cfg = AdmissionConfig {
            batch_sample_steps: 100,
            ..AdmissionConfig::default()
        };
        let mut q = Admission::new(cfg);
        q.admit(pending("flood", 0, 100, t)).unwrap();
        q.admit(pending("flood", 1, 100, t)).unwrap();
        assert_eq!(served(&q.next_batch(t)), vec![0]);
        // The controller's query arrives while the flood's first batch is in flight, after the
        // flood's second query: it is served next all the same.
        q.admit(pending("ctl", 9, 100, t + Duration::from_millis(1)))
            .unwrap();
        q.admit(pending("flood", 2, 100, t + Duration::from_millis(2)))
            .unwrap();
        assert_eq!(served(&q.next_batch(t)), vec![9]);
        assert_eq!(served(&q.next_batch(t)), vec![1]);
        assert_eq!(served(&q.next_batch(t)), vec![2]);
        assert!(q.next_batch(t).serve.is_empty());
        assert_eq!(q.queued_sample_steps(), 0);
    }

    #[test]
    fn a_batch_takes_one_query_of_each_client_up_to_its_size() {
        let t = Instant::now();
        let cfg = AdmissionConfig {
            batch_sample_steps: 300,
            ..AdmissionConfig::default()
        };
        let mut q = Admission::new(cfg);
        for (i, c) in ["a", "b", "c", "d"].iter().enumerate() {
            q.admit(pending(c, i as u32, 100, t)).unwrap();
            q.admit(pending(c, 10 + i as u32, 100, t)).unwrap();
        }
        assert_eq!(served(&q.next_batch(t)), vec![0, 1, 2]);
        // d was not served yet: first in the next batch, then a, b again (their next tickets
        // were taken when this batch was drawn, in the order they were served).
        assert_eq!(served(&q.next_batch(t)), vec![3, 10, 11]);
        assert_eq!(served(&q.next_batch(t)), vec![12, 13]);
    }

    #[test]
    fn a_query_larger_than_a_batch_is_served_alone() {
        let t = Instant::now();
        let cfg = AdmissionConfig {
            batch_sample_steps: 50,
            ..AdmissionConfig::default()
        };
        let mut q = Admission::new(cfg);
        q.admit(pending("a", 0, 100, t)).unwrap();
        q.admit(pending("b", 1, 10, t)).unwrap();
        assert_eq!(served(&q.next_batch(t)), vec![0]);
        assert_eq!(served(&q.next_batch(t)), vec![1]);
    }

    #[test]
    fn queries_whose_clients_gave_up_are_dropped_not_served() {
        let t = Instant::now();
        let mut q = Admission::new(AdmissionConfig::default());
        let mut p = pending("a", 0, 100, t);
        p.budget = Some(Duration::from_millis(50));
        q.admit(p).unwrap();
        q.admit(pending("b", 1, 100, t)).unwrap();
        let b = q.next_batch(t + Duration::from_millis(60));
        assert_eq!(served(&b), vec![1]);
        assert_eq!(b.expired.iter().map(|p| p.item).collect::<Vec<_>>(), [0]);
        assert_eq!(q.stats().expired, 1);
        assert_eq!(q.queued_sample_steps(), 0);
    }

    #[test]
    fn the_queue_holds_at_most_its_budget_of_sample_steps() {
        let t = Instant::now();
        let cfg = AdmissionConfig {
            queued_sample_steps: 250,
            ..AdmissionConfig::default()
        };
        let mut q = Admission::new(cfg);
        q.admit(pending("a", 0, 100, t)).unwrap();
        q.admit(pending("b", 1, 100, t)).unwrap();
        let r = q.admit(pending("c", 2, 100, t)).unwrap_err();
        assert!(matches!(r.1, Refusal::Busy { queued: 200, .. }));
        // One query larger than the budget is still taken into an empty queue.
        let mut empty = Admission::new(cfg);
        assert!(empty.admit(pending("a", 0, 1000, t)).is_ok());
    }

    #[test]
    fn the_number_of_clients_is_bounded() {
        let t = Instant::now();
        let cfg = AdmissionConfig {
            max_clients: 2,
            ..AdmissionConfig::default()
        };
        let mut q = Admission::new(cfg);
        q.admit(pending("a", 0, 1, t)).unwrap();
        q.admit(pending("b", 1, 1, t)).unwrap();
        let r = q.admit(pending("c", 2, 1, t)).unwrap_err();
        assert_eq!(r.1, Refusal::TooManyClients { limit: 2 });
        q.next_batch(t);
        assert!(q.admit(pending("c", 2, 1, t)).is_ok());
    }

    proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(20261225),
            ..proptest::prelude::ProptestConfig::default()
        })]
        /// Whatever arrives, in whatever order: the queue never holds more than its budgets,
        /// every admitted query leaves exactly once (served or expired), and a client that has a
        /// query queued when a batch is taken is served within the next batch that has room.
        #[test]
        fn the_queue_keeps_its_bounds_and_loses_nothing(
            ops in prop::collection::vec((0u8..6, 1u64..400, any::<bool>()), 1..200),
        ) {
            let t0 = Instant::now();
            let cfg = AdmissionConfig {
                per_client: 2,
                queued_sample_steps: 1000,
                batch_sample_steps: 500,
                max_clients: 4,
            };
            let mut q = Admission::new(cfg);
            let (mut admitted, mut out) = (0u64, 0u64);
            // Batches each client with a query queued has waited without being served.
            let mut waiting: std::collections::HashMap<String, u64> = Default::default();
            for (i, (client, steps, take)) in ops.into_iter().enumerate() {
                let now = t0 + Duration::from_millis(i as u64);
                if take {
                    let b = q.next_batch(now);
                    out += (b.serve.len() + b.expired.len()) as u64;
                    let steps: u64 = b.serve.iter().map(|p| p.sample_steps).sum();
                    prop_assert!(b.serve.len() <= 1 || steps <= cfg.batch_sample_steps);
                    let mut seen = std::collections::HashSet::new();
                    for p in &b.serve {
                        prop_assert!(seen.insert(p.client.clone()), "one query per client");
                        waiting.insert(p.client.clone(), 0);
                    }
                    for (c, n) in waiting.iter_mut() {
                        if !seen.contains(c) {
                            *n += 1;
                        }
                    }
                    // With at most 4 clients and at least one query a batch, a client waits
                    // at most 3 batches.
                    waiting.retain(|c, _| q.clients.iter().any(|k| &k.client == c && !k.pending.is_empty()));
                    for (c, n) in &waiting {
                        prop_assert!(*n <= 3, "{} waited {} batches", c, n);
                    }
                } else {
                    let name = format!("c{client}");
                    let mut p = pending(&name, i as u32, steps, now);
                    p.budget = Some(Duration::from_millis(50));
                    if q.admit(p).is_ok() {
                        admitted += 1;
                        waiting.entry(name).or_insert(0);
                    }
                }
                prop_assert!(q.queued_sample_steps() <= cfg.queued_sample_steps.max(400));
                prop_assert!(q.clients.len() <= cfg.max_clients);
                prop_assert!(q.clients.iter().all(|c| c.pending.len() <= cfg.per_client));
            }
            let end = q.next_batch(t0 + Duration::from_secs(60));
            out += (end.serve.len() + end.expired.len()) as u64;
            prop_assert_eq!(admitted, out + q.queued() as u64);
        }
    }
}
