//! The episode table: ids, the episode cap, per-episode locks and idle eviction. Each episode
//! has its own mutex, so steps of different episodes never wait on each other; the table's
//! own lock is held only to look an id up, insert or remove.
//!
//! Under each episode's lock lives a [`ServedEpisode`]: the model's episode, the steps taken
//! on it, and its [`DisplayTrail`]. The served episode changes the model's episode only
//! through its named methods ([`ServedEpisode::step`], [`ServedEpisode::reset`],
//! [`ServedEpisode::batch_item`]), and each tells the trail of the change (a step or a reset).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use explorer_model::{
    splitmix64, AutoReset, Episode, ItemStep, Outcome, RuleSet, SimError, StepResult,
};
use parking_lot::Mutex;

use super::display_trail::DisplayTrail;
use super::prom_metrics::EpisodeEnds;
use super::status::ServiceError;
use crate::render::{Scene, TrajectoryRecorder};

/// An episode as the server holds it.
#[derive(Debug)]
pub struct ServedEpisode {
    episode: Episode,
    /// Steps taken on it since creation, over all resets.
    total_steps: u64,
    trail: DisplayTrail,
    /// Counts this episode's ends (by the step that ends it) for the metrics.
    ends: EpisodeEnds,
}

impl ServedEpisode {
    fn new(episode: Episode, ends: EpisodeEnds) -> ServedEpisode {
        let trail = DisplayTrail::new(&episode);
        ServedEpisode {
            episode,
            total_steps: 0,
            trail,
            ends,
        }
    }

    /// The episode.
    pub fn episode(&self) -> &Episode {
        &self.episode
    }

    /// Steps taken since creation, over all resets.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }

    /// The episode and the trajectory for the display (replayed as far as the episode went,
    /// see [`DisplayTrail::trajectory`]).
    pub fn display(&mut self) -> (&Episode, &TrajectoryRecorder) {
        (&self.episode, self.trail.trajectory())
    }

    /// The scene of the episode now, with its whole trajectory and `caption` (only copies: the
    /// caller draws it outside the lock).
    pub fn scene(&mut self, caption: impl Into<String>) -> Scene {
        let (episode, trail) = self.display();
        Scene::new(episode, trail).with_caption(caption)
    }

    /// Counts the changes of this episode.
    pub fn version(&self) -> u64 {
        self.trail.version()
    }

    /// One step.
    pub fn step(&mut self, action: [f64; 2]) -> Result<StepResult, SimError> {
        let result = self.episode.step(action)?;
        self.took(&result);
        self.trail.on_step(action);
        Ok(result)
    }

    /// A reset, with a new seed or continuing the episode's stream.
    pub fn reset(&mut self, seed: Option<u64>) {
        self.episode.reset(seed);
        self.trail.on_reset(&self.episode);
    }

    /// One item of a batch under `mode` (the model's autoreset semantics).
    pub fn batch_item(&mut self, action: [f64; 2], mode: AutoReset) -> Result<ItemStep, SimError> {
        let item = mode.step(&mut self.episode, action)?;
        match item {
            ItemStep::Stepped { reset: false, .. } => self.trail.on_step(action),
            ItemStep::Stepped { reset: true, .. } | ItemStep::Reset => {
                self.trail.on_reset(&self.episode)
            }
        }
        if let ItemStep::Stepped { result, .. } = &item {
            self.took(result);
        }
        Ok(item)
    }

    /// Counts a step taken: the episode's steps, and its end (by outcome) if the step ended it.
    fn took(&mut self, result: &StepResult) {
        self.total_steps += 1;
        if let Some(outcome) = result.info.outcome {
            self.ends.record(outcome);
        }
    }
}

/// A lock on a served episode that owns its reference and may move between threads (a
/// StepBatch locks on one thread and steps on others).
pub type EpisodeLock = parking_lot::ArcMutexGuard<parking_lot::RawMutex, ServedEpisode>;

/// One entry of the table.
#[derive(Debug)]
pub struct TableEntry {
    /// The numeric part of the id.
    number: u64,
    served: Arc<Mutex<ServedEpisode>>,
    /// When the episode was last touched, ns since the table's start.
    last_touch: AtomicU64,
}

impl TableEntry {
    /// The numeric part of the id (creation order; the batches' lock order).
    pub fn number(&self) -> u64 {
        self.number
    }

    /// Locks the episode. (parking_lot's mutex has no poisoning; every use of the model runs
    /// under `catch_unwind` and drops a panicked episode instead.)
    pub fn lock(&self) -> EpisodeLock {
        self.served.lock_arc()
    }
}

/// A summary of a held episode, for ListEpisodes and the web view.
#[derive(Debug, Clone)]
pub struct Listed {
    /// Its id.
    pub id: String,
    /// Time since its last use.
    pub idle: Duration,
    /// Its entry, to read the episode.
    pub entry: Arc<TableEntry>,
}

/// What the lists of episodes show of one (ListEpisodes, the web view's `/api/episodes`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EpisodeSummary {
    /// Its id.
    pub id: String,
    /// Steps since its last reset.
    pub step: u32,
    /// Its step limit.
    pub step_limit: u32,
    /// Its operating cycle τ, s.
    pub tau: f64,
    /// Its outcome, once it has ended.
    pub outcome: Option<Outcome>,
    /// Its rule set.
    pub rules: RuleSet,
    /// Whether it was created with privileged info.
    pub privileged_info: bool,
    /// Steps since creation, over all resets.
    pub total_steps: u64,
    /// Seconds since its last use.
    pub idle_seconds: f64,
}

impl Listed {
    /// The summary of the listed episode now (under its lock, briefly).
    pub fn summary(self) -> EpisodeSummary {
        let served = self.entry.lock();
        let ep = served.episode();
        let p = ep.params();
        EpisodeSummary {
            step: ep.steps(),
            step_limit: p.step_limit,
            tau: p.tau,
            outcome: ep.outcome(),
            rules: p.rules,
            privileged_info: p.privileged_info,
            total_steps: served.total_steps(),
            idle_seconds: self.idle.as_secs_f64(),
            id: self.id,
        }
    }
}

/// The path of an id in a request, built only on error.
pub trait IdField {
    /// The path.
    fn path(&self) -> String;
}

impl IdField for &str {
    fn path(&self) -> String {
        (*self).to_owned()
    }
}

impl<F: Fn() -> String> IdField for F {
    fn path(&self) -> String {
        self()
    }
}

/// The table's hasher of episode numbers. The numbers come from the server's own counter, so
/// no client picks a key and SipHash's guard against chosen keys buys nothing; one multiply
/// by an odd constant (Fibonacci hashing) keeps consecutive numbers in distinct buckets and
/// spreads the high bits that the map's control bytes use. A StepBatch looks up every item's
/// episode (docs/results/benchmarks.md, "ids and their table, and the decoder").
#[derive(Debug, Default, Clone, Copy)]
struct NumberHasher(u64);

impl Hasher for NumberHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(self.0.rotate_left(8) ^ u64::from(b));
        }
    }

    fn write_u64(&mut self, n: u64) {
        self.0 = n.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

/// The prefix of the ids of server instance `instance`.
fn id_prefix(instance: u32) -> String {
    format!("ep-{instance:08x}-")
}

/// The held episodes by number.
type Numbers = HashMap<u64, Arc<TableEntry>, BuildHasherDefault<NumberHasher>>;

/// The episodes a server holds.
#[derive(Debug)]
pub struct EpisodeTable {
    episodes: RwLock<Numbers>,
    next: AtomicU64,
    cap: usize,
    start: Instant,
    /// "ep-<instance>-", with the instance (8 lower-case hex digits) distinguishing the ids
    /// of this server from those of an earlier run: what every id of this server starts with.
    id_prefix: String,
    /// The counters of ended episodes each inserted episode gets.
    ends: EpisodeEnds,
}

impl EpisodeTable {
    /// An empty table holding at most `cap` episodes.
    pub fn new(cap: usize) -> EpisodeTable {
        let start = Instant::now();
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let instance = splitmix64(wall ^ u64::from(std::process::id())) as u32;
        EpisodeTable {
            episodes: RwLock::new(Numbers::default()),
            next: AtomicU64::new(1),
            cap,
            start,
            id_prefix: id_prefix(instance),
            ends: EpisodeEnds::default(),
        }
    }

    /// The table, with `ends` counting the ends of its episodes (the server's metrics).
    pub fn counting_ends(mut self, ends: EpisodeEnds) -> EpisodeTable {
        self.ends = ends;
        self
    }

    /// The episode cap.
    pub fn cap(&self) -> usize {
        self.cap
    }

    /// Episodes held now.
    pub fn len(&self) -> usize {
        self.read().len()
    }

    /// Whether no episode is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Numbers> {
        self.episodes.read().unwrap_or_else(|p| p.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, Numbers> {
        self.episodes.write().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }

    /// The text id of episode number `n`.
    pub fn format_id(&self, n: u64) -> String {
        format!("{}{n}", self.id_prefix)
    }

    /// The number in an id of this server, if it is one. Ids are opaque and matched exactly:
    /// only the form [`EpisodeTable::format_id`] writes is accepted (no sign, no leading
    /// zero, no upper-case hex), so no two strings name the same episode.
    fn parse_id(&self, id: &str) -> Option<u64> {
        // The prefix is this instance's, spelled as `format_id` spells it.
        let n = id.strip_prefix(self.id_prefix.as_str())?;
        let canonical =
            !n.is_empty() && !n.starts_with('0') && n.bytes().all(|b| b.is_ascii_digit());
        if !canonical {
            return None;
        }
        n.parse().ok()
    }

    /// Adds an episode; fails when the cap is reached. Returns its id.
    pub fn insert(&self, episode: Episode) -> Result<String, ServiceError> {
        let mut table = self.write();
        if table.len() >= self.cap {
            return Err(ServiceError::EpisodeCap { cap: self.cap });
        }
        let number = self.next.fetch_add(1, Ordering::Relaxed);
        table.insert(
            number,
            Arc::new(TableEntry {
                number,
                served: Arc::new(Mutex::new(ServedEpisode::new(episode, self.ends.clone()))),
                last_touch: AtomicU64::new(self.now()),
            }),
        );
        Ok(self.format_id(number))
    }

    /// The entry of `id` in `table`, touched at `now` (its idle time restarts); `field` is
    /// the id's request path.
    fn lookup(
        &self,
        table: &Numbers,
        id: &str,
        field: impl IdField,
        now: u64,
    ) -> Result<Arc<TableEntry>, ServiceError> {
        if id.is_empty() {
            return Err(ServiceError::invalid(
                field.path(),
                "is empty: allowed an episode id returned by CreateEpisode or Restore",
            ));
        }
        let entry = self
            .parse_id(id)
            .and_then(|n| table.get(&n).cloned())
            .ok_or_else(|| ServiceError::not_found(id))?;
        entry.last_touch.store(now, Ordering::Relaxed);
        Ok(entry)
    }

    /// The entry of `id`, touched (its idle time restarts).
    pub fn get(&self, id: &str, field: impl IdField) -> Result<Arc<TableEntry>, ServiceError> {
        self.lookup(&self.read(), id, field, self.now())
    }

    /// The entries of many ids under one look-up of the table, each touched; `field(i)` is
    /// the path of id `i`, built only on error.
    pub fn get_many<'a>(
        &self,
        ids: impl IntoIterator<Item = &'a str>,
        field: impl Fn(usize) -> String,
    ) -> Result<Vec<Arc<TableEntry>>, ServiceError> {
        let now = self.now();
        let table = self.read();
        ids.into_iter()
            .enumerate()
            .map(|(i, id)| self.lookup(&table, id, || field(i), now))
            .collect()
    }

    /// The entry of `id` if it is held, without touching it: a watcher (the web view) must
    /// not keep an episode from being evicted.
    pub fn peek(&self, id: &str) -> Option<Arc<TableEntry>> {
        self.parse_id(id).and_then(|n| self.read().get(&n).cloned())
    }

    /// Runs `f` on the episode of `id` under its lock, as [`EpisodeTable::run_locked`].
    pub fn with<R>(
        &self,
        id: &str,
        field: impl IdField,
        f: impl FnOnce(&mut ServedEpisode) -> Result<R, ServiceError>,
    ) -> Result<R, ServiceError> {
        let entry = self.get(id, field)?;
        self.run_locked(&entry, f)
    }

    /// Runs `f` on the episode of `entry` under its lock. A panic inside `f` (a bug) drops
    /// the episode and returns an internal error instead of taking the server down.
    pub fn run_locked<R>(
        &self,
        entry: &TableEntry,
        f: impl FnOnce(&mut ServedEpisode) -> Result<R, ServiceError>,
    ) -> Result<R, ServiceError> {
        let mut served = entry.lock();
        match catch_unwind(AssertUnwindSafe(|| f(&mut served))) {
            Ok(result) => result,
            Err(_) => {
                drop(served);
                Err(self.drop_panicked(entry.number))
            }
        }
    }

    /// Drops episode `number`, on which the model panicked (its state is unknown), and
    /// returns the error the call gets.
    pub fn drop_panicked(&self, number: u64) -> ServiceError {
        self.remove_number(number);
        ServiceError::Internal(format!(
            "the model panicked on episode {}; the episode was dropped",
            self.format_id(number)
        ))
    }

    /// Removes `id`; fails when it is unknown.
    pub fn remove(&self, id: &str, field: &str) -> Result<(), ServiceError> {
        let entry = self.get(id, field)?;
        if self.remove_number(entry.number) {
            Ok(())
        } else {
            Err(ServiceError::not_found(id))
        }
    }

    fn remove_number(&self, number: u64) -> bool {
        self.write().remove(&number).is_some()
    }

    /// Removes every episode untouched for `timeout` or longer; returns their ids.
    pub fn evict_idle(&self, timeout: Duration) -> Vec<String> {
        let now = self.now();
        let limit = timeout.as_nanos() as u64;
        let mut table = self.write();
        let idle: Vec<u64> = table
            .iter()
            .filter(|(_, s)| now.saturating_sub(s.last_touch.load(Ordering::Relaxed)) >= limit)
            .map(|(&n, _)| n)
            .collect();
        for n in &idle {
            table.remove(n);
        }
        idle.into_iter().map(|n| self.format_id(n)).collect()
    }

    /// Every held episode, in creation order.
    pub fn list(&self) -> Vec<Listed> {
        let now = self.now();
        let mut entries: Vec<Arc<TableEntry>> = self.read().values().cloned().collect();
        entries.sort_by_key(|s| s.number);
        entries
            .into_iter()
            .map(|entry| Listed {
                id: self.format_id(entry.number),
                idle: Duration::from_nanos(
                    now.saturating_sub(entry.last_touch.load(Ordering::Relaxed)),
                ),
                entry,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::TRAIL_CAP;
    use explorer_model::Params;

    fn episode() -> Episode {
        Episode::new(Params::default(), 1).unwrap()
    }

    #[test]
    fn cap_ids_and_removal() {
        let r = EpisodeTable::new(2);
        let a = r.insert(episode()).unwrap();
        let b = r.insert(episode()).unwrap();
        assert_ne!(a, b);
        assert_eq!(
            r.insert(episode()).unwrap_err(),
            ServiceError::EpisodeCap { cap: 2 }
        );
        r.remove(&a, "episode_id").unwrap();
        assert!(matches!(
            r.get(&a, "episode_id"),
            Err(ServiceError::NotFound { .. })
        ));
        let c = r.insert(episode()).unwrap();
        assert_ne!(a, c, "ids are never reused");
        assert_eq!(r.list().len(), 2);
    }

    #[test]
    fn foreign_malformed_and_aliased_ids_are_not_found() {
        let mut r = EpisodeTable::new(4);
        // An instance with hex letters, so that the upper-case alias differs from the id.
        r.id_prefix = id_prefix(0x00ab_cdef);
        let a = r.insert(episode()).unwrap();
        let (head, n) = a.rsplit_once('-').unwrap();
        let foreign = a.replacen("ep-", "ep-0", 1);
        let aliases = [
            format!("{head}-+{n}"),
            format!("{head}-0{n}"),
            a.to_uppercase().replacen("EP-", "ep-", 1),
            format!("{a} "),
        ];
        assert!(r.get(&a, "episode_id").is_ok());
        for id in [foreign.as_str(), "ep-", "ep-zz-1", "hello", "ep-00000000-1"]
            .into_iter()
            .chain(aliases.iter().map(String::as_str))
        {
            assert!(
                matches!(r.get(id, "episode_id"), Err(ServiceError::NotFound { .. })),
                "{id}"
            );
        }
        assert!(matches!(
            r.get("", "episode_id"),
            Err(ServiceError::InvalidArgument { .. })
        ));
    }

    #[test]
    fn a_panic_drops_only_that_episode() {
        let r = EpisodeTable::new(4);
        let a = r.insert(episode()).unwrap();
        let b = r.insert(episode()).unwrap();
        let e = r
            .with(&a, "episode_id", |_| -> Result<(), ServiceError> {
                panic!("a bug")
            })
            .unwrap_err();
        assert!(matches!(e, ServiceError::Internal(_)));
        assert!(r.get(&a, "episode_id").is_err());
        assert!(r.get(&b, "episode_id").is_ok());
    }

    #[test]
    fn every_change_is_recorded_up_to_the_cap() {
        let r = EpisodeTable::new(2);
        let params = Params {
            step_limit: 20_000,
            ..Params::default()
        };
        let a = r.insert(Episode::new(params, 3).unwrap()).unwrap();
        let entry = r.get(&a, "episode_id").unwrap();
        assert_eq!(
            entry.lock().display().1.samples().len(),
            1,
            "the reset is recorded"
        );
        let step = |ep: &mut ServedEpisode| {
            ep.step([0.3, 0.0])
                .map(|_| ())
                .map_err(|error| ServiceError::Sim { error, field: None })
        };
        r.with(&a, "episode_id", step).unwrap();
        assert_eq!(entry.lock().display().1.latest().map(|s| s.step), Some(1));
        assert_eq!(entry.lock().total_steps(), 1);
        // A read leaves the trajectory as it was.
        let version = entry.lock().version();
        assert_eq!(entry.lock().version(), version);
        for _ in 0..TRAIL_CAP + 10 {
            r.with(&a, "episode_id", step).unwrap();
        }
        {
            let mut served = entry.lock();
            assert_eq!(served.display().1.samples().len(), TRAIL_CAP);
            assert!(served.episode().steps() as usize > TRAIL_CAP);
        }
        r.with(&a, "episode_id", |ep| {
            ep.reset(None);
            Ok(())
        })
        .unwrap();
        assert_eq!(entry.lock().display().1.samples().len(), 1);
        assert_eq!(
            entry.lock().total_steps(),
            TRAIL_CAP as u64 + 11,
            "steps survive a reset"
        );
    }

    #[test]
    fn a_batch_item_counts_only_real_steps() {
        let r = EpisodeTable::new(2);
        let params = Params {
            step_limit: 1,
            ..Params::default()
        };
        let a = r.insert(Episode::new(params, 3).unwrap()).unwrap();
        let entry = r.get(&a, "episode_id").unwrap();
        let mut served = entry.lock();
        let before = served.version();
        assert!(served
            .batch_item([0.0; 2], AutoReset::NextStep)
            .unwrap()
            .stepped());
        assert!(!served
            .batch_item([0.0; 2], AutoReset::NextStep)
            .unwrap()
            .stepped());
        assert_eq!(served.total_steps(), 1);
        assert_eq!(served.version(), before + 2, "each item is recorded");
    }

    #[test]
    fn idle_episodes_are_evicted() {
        let r = EpisodeTable::new(4);
        let a = r.insert(episode()).unwrap();
        assert!(r.evict_idle(Duration::from_secs(3600)).is_empty());
        assert_eq!(r.evict_idle(Duration::ZERO), vec![a]);
        assert!(r.is_empty());
    }
}
