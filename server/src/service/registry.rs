//! The episode table: ids, the episode cap, per-episode locks and idle eviction. Each episode
//! has its own mutex, so steps of different episodes never wait on each other; the table's
//! own lock is held only to look an id up, insert or remove. Beside each episode, under the
//! same lock, lives the trajectory recorded of it for the display ([`EpisodeGuard`]).

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};

use parking_lot::Mutex;
use std::ops::{Deref, DerefMut};
use std::time::{Duration, Instant};

use super::status::ServiceError;
use crate::render::TrajectoryRecorder;
use crate::sim::{splitmix64, Episode};

/// Most samples recorded of one episode between resets (a D3 episode has 4001; a sample is
/// 72 bytes, so at most 590 kB an episode): a client that sets a huge step limit cannot grow
/// the server's memory without bound. Past it the trajectory stops growing until the next
/// reset; the current state is always shown.
pub const TRAIL_CAP: usize = 1 << 13;

/// An episode and the trajectory recorded of it, behind one lock.
#[derive(Debug)]
pub struct Held {
    episode: Episode,
    trail: TrajectoryRecorder,
    /// Counts the recordings, so that a watcher sees any change (a reset included).
    version: u64,
}

impl Held {
    fn new(episode: Episode) -> Held {
        // Room for a whole episode up front: a trajectory that grew by doubling would copy
        // itself and fault in fresh pages as it went. (Pages are only touched as the episode
        // runs, so a long limit costs address space, not memory.)
        let room = episode.params().step_limit.min(TRAIL_CAP as u32 - 1);
        let mut held = Held {
            episode,
            trail: TrajectoryRecorder::with_capacity(room),
            version: 0,
        };
        held.record();
        held
    }

    /// Records the episode's current state: a push of one sample (or a truncation after a
    /// reset or a restore).
    fn record(&mut self) {
        let full = self.trail.samples().len() >= TRAIL_CAP
            && self
                .trail
                .latest()
                .is_some_and(|s| s.step < self.episode.steps());
        if !full {
            self.trail.record(&self.episode);
        }
        self.version += 1;
    }
}

/// An owned, sendable lock on an episode (a StepBatch locks on one thread and steps on
/// others). It derefs to the episode; once the episode has been borrowed mutably, dropping
/// the guard records the episode's state in its trajectory. That makes the guard the one
/// place where every change of state (create, reset, step, batch, stream, restore) is
/// recorded.
pub struct EpisodeGuard {
    held: parking_lot::ArcMutexGuard<parking_lot::RawMutex, Held>,
    changed: bool,
}

/// The guard a StepBatch holds.
pub type OwnedEpisodeGuard = EpisodeGuard;

impl std::fmt::Debug for EpisodeGuard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeGuard")
            .field("step", &self.held.episode.steps())
            .field("changed", &self.changed)
            .finish_non_exhaustive()
    }
}

impl EpisodeGuard {
    /// The trajectory recorded so far (up to the last release of a changing lock).
    pub fn trail(&self) -> &TrajectoryRecorder {
        &self.held.trail
    }

    /// Counts the recordings of this episode; it changes whenever the episode does.
    pub fn version(&self) -> u64 {
        self.held.version
    }

    /// Forgets that the episode was changed: after a panic inside the model its state is
    /// unknown (and it is being dropped), so it is not recorded.
    pub fn discard(&mut self) {
        self.changed = false;
    }
}

impl Deref for EpisodeGuard {
    type Target = Episode;

    fn deref(&self) -> &Episode {
        &self.held.episode
    }
}

impl DerefMut for EpisodeGuard {
    fn deref_mut(&mut self) -> &mut Episode {
        self.changed = true;
        &mut self.held.episode
    }
}

impl Drop for EpisodeGuard {
    fn drop(&mut self) {
        if self.changed {
            self.held.record();
        }
    }
}

/// One held episode.
#[derive(Debug)]
pub struct Slot {
    /// The numeric part of the id.
    number: u64,
    /// The episode and its trajectory; locked for every use.
    held: Arc<Mutex<Held>>,
    /// When the episode was last touched, ns since the registry's start.
    last_touch: AtomicU64,
    /// Steps taken on it since creation, over all resets.
    total_steps: AtomicU64,
}

impl Slot {
    /// The numeric part of the id (creation order).
    pub fn number(&self) -> u64 {
        self.number
    }

    /// Steps taken since creation, over all resets.
    pub fn total_steps(&self) -> u64 {
        self.total_steps.load(Ordering::Relaxed)
    }

    /// Counts `n` steps.
    pub fn add_steps(&self, n: u64) {
        self.total_steps.fetch_add(n, Ordering::Relaxed);
    }

    /// Locks the episode. (parking_lot's mutex has no poisoning; every use of the model runs
    /// under `catch_unwind` and drops a panicked episode instead.)
    pub fn lock(&self) -> EpisodeGuard {
        self.lock_owned()
    }

    /// Locks the episode with a guard that owns its reference and may move between threads
    /// (a StepBatch locks on one thread and steps on others).
    pub fn lock_owned(&self) -> OwnedEpisodeGuard {
        EpisodeGuard {
            held: self.held.lock_arc(),
            changed: false,
        }
    }
}

/// A summary of a held episode, for ListEpisodes.
#[derive(Debug, Clone)]
pub struct Listed {
    /// Its id.
    pub id: String,
    /// Steps since creation.
    pub total_steps: u64,
    /// Time since its last use.
    pub idle: Duration,
    /// Its slot, to read the episode.
    pub slot: Arc<Slot>,
}

/// The episodes a server holds.
#[derive(Debug)]
pub struct Registry {
    episodes: RwLock<HashMap<u64, Arc<Slot>>>,
    next: AtomicU64,
    cap: usize,
    start: Instant,
    /// Distinguishes the ids of this server from those of an earlier run.
    instance: u32,
}

impl Registry {
    /// An empty registry holding at most `cap` episodes.
    pub fn new(cap: usize) -> Registry {
        let start = Instant::now();
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let instance = splitmix64(wall ^ u64::from(std::process::id())) as u32;
        Registry {
            episodes: RwLock::new(HashMap::new()),
            next: AtomicU64::new(1),
            cap,
            start,
            instance,
        }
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

    fn read(&self) -> std::sync::RwLockReadGuard<'_, HashMap<u64, Arc<Slot>>> {
        self.episodes.read().unwrap_or_else(|p| p.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, HashMap<u64, Arc<Slot>>> {
        self.episodes.write().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }

    /// The text id of episode number `n`.
    pub fn format_id(&self, n: u64) -> String {
        format!("ep-{:08x}-{n}", self.instance)
    }

    /// The number in an id of this server, if it is one.
    fn parse_id(&self, id: &str) -> Option<u64> {
        let rest = id.strip_prefix("ep-")?;
        let (instance, n) = rest.split_once('-')?;
        if u32::from_str_radix(instance, 16).ok()? != self.instance || instance.len() != 8 {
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
            Arc::new(Slot {
                number,
                held: Arc::new(Mutex::new(Held::new(episode))),
                last_touch: AtomicU64::new(self.now()),
                total_steps: AtomicU64::new(0),
            }),
        );
        Ok(self.format_id(number))
    }

    /// The slot of `id`, touched (its idle time restarts).
    pub fn get(&self, id: &str, field: &str) -> Result<Arc<Slot>, ServiceError> {
        self.get_at(id, || field.to_owned())
    }

    /// [`Registry::get`] with the field's path built only on error.
    pub fn get_at(
        &self,
        id: &str,
        field: impl FnOnce() -> String,
    ) -> Result<Arc<Slot>, ServiceError> {
        if id.is_empty() {
            return Err(ServiceError::invalid(
                field(),
                "is empty: allowed an episode id returned by CreateEpisode or Restore",
            ));
        }
        let slot = self
            .parse_id(id)
            .and_then(|n| self.read().get(&n).cloned())
            .ok_or_else(|| ServiceError::NotFound { id: id.to_owned() })?;
        slot.last_touch.store(self.now(), Ordering::Relaxed);
        Ok(slot)
    }

    /// The slot of `id` if it is held, without touching it: a watcher (the web view) must not
    /// keep an episode from being evicted.
    pub fn peek(&self, id: &str) -> Option<Arc<Slot>> {
        self.parse_id(id).and_then(|n| self.read().get(&n).cloned())
    }

    /// The slots of many ids under one look-up of the table, each touched; `field(i)` is the
    /// path of id `i`, built only on error.
    pub fn get_many<'a>(
        &self,
        ids: impl IntoIterator<Item = &'a str>,
        field: impl Fn(usize) -> String,
    ) -> Result<Vec<Arc<Slot>>, ServiceError> {
        let now = self.now();
        let table = self.read();
        ids.into_iter()
            .enumerate()
            .map(|(i, id)| {
                if id.is_empty() {
                    return Err(ServiceError::invalid(
                        field(i),
                        "is empty: allowed an episode id returned by CreateEpisode or Restore",
                    ));
                }
                let slot = self
                    .parse_id(id)
                    .and_then(|n| table.get(&n).cloned())
                    .ok_or_else(|| ServiceError::NotFound { id: id.to_owned() })?;
                slot.last_touch.store(now, Ordering::Relaxed);
                Ok(slot)
            })
            .collect()
    }

    /// Runs `f` on the episode of `id` under its lock. A panic inside `f` (a bug) drops the
    /// episode and returns an internal error instead of taking the server down.
    pub fn with<R>(
        &self,
        id: &str,
        field: &str,
        f: impl FnOnce(&mut Episode) -> Result<R, ServiceError>,
    ) -> Result<R, ServiceError> {
        let slot = self.get(id, field)?;
        self.run_locked(&slot, f)
    }

    /// Runs `f` on the episode of `slot` under its lock, as [`Registry::with`].
    pub fn run_locked<R>(
        &self,
        slot: &Slot,
        f: impl FnOnce(&mut Episode) -> Result<R, ServiceError>,
    ) -> Result<R, ServiceError> {
        let mut guard = slot.lock();
        match catch_unwind(AssertUnwindSafe(|| f(&mut guard))) {
            Ok(result) => result,
            Err(_) => {
                guard.discard();
                drop(guard);
                self.remove_number(slot.number);
                Err(ServiceError::Internal(format!(
                    "the model panicked on episode {}; the episode was dropped",
                    self.format_id(slot.number)
                )))
            }
        }
    }

    /// Removes `id`; fails when it is unknown.
    pub fn remove(&self, id: &str, field: &str) -> Result<(), ServiceError> {
        let slot = self.get(id, field)?;
        if self.remove_number(slot.number) {
            Ok(())
        } else {
            Err(ServiceError::NotFound { id: id.to_owned() })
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
        let mut slots: Vec<Arc<Slot>> = self.read().values().cloned().collect();
        slots.sort_by_key(|s| s.number);
        slots
            .into_iter()
            .map(|slot| Listed {
                id: self.format_id(slot.number),
                total_steps: slot.total_steps(),
                idle: Duration::from_nanos(
                    now.saturating_sub(slot.last_touch.load(Ordering::Relaxed)),
                ),
                slot,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Params;

    fn episode() -> Episode {
        Episode::new(Params::default(), 1).unwrap()
    }

    #[test]
    fn cap_ids_and_removal() {
        let r = Registry::new(2);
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
    fn foreign_and_malformed_ids_are_not_found() {
        let r = Registry::new(4);
        let a = r.insert(episode()).unwrap();
        let foreign = a.replacen("ep-", "ep-0", 1);
        for id in [foreign.as_str(), "ep-", "ep-zz-1", "hello", "ep-00000000-1"] {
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
        let r = Registry::new(4);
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
        let r = Registry::new(2);
        let params = Params {
            step_limit: 20_000,
            ..Params::default()
        };
        let a = r.insert(Episode::new(params, 3).unwrap()).unwrap();
        let slot = r.get(&a, "episode_id").unwrap();
        assert_eq!(
            slot.lock().trail().samples().len(),
            1,
            "the reset is recorded"
        );
        let step = |ep: &mut Episode| {
            ep.step([0.3, 0.0])
                .map(|_| ())
                .map_err(|error| ServiceError::Sim { error, field: None })
        };
        r.with(&a, "episode_id", step).unwrap();
        {
            let guard = slot.lock();
            assert_eq!(guard.trail().latest().map(|s| s.step), Some(1));
        }
        // A read leaves the trajectory as it was.
        let version = slot.lock().version();
        assert_eq!(slot.lock().version(), version);
        for _ in 0..TRAIL_CAP + 10 {
            r.with(&a, "episode_id", step).unwrap();
        }
        {
            let guard = slot.lock();
            assert_eq!(guard.trail().samples().len(), TRAIL_CAP);
            assert!(guard.steps() as usize > TRAIL_CAP);
        }
        r.with(&a, "episode_id", |ep| {
            ep.reset(None);
            Ok(())
        })
        .unwrap();
        assert_eq!(slot.lock().trail().samples().len(), 1);
    }

    #[test]
    fn idle_episodes_are_evicted() {
        let r = Registry::new(4);
        let a = r.insert(episode()).unwrap();
        assert!(r.evict_idle(Duration::from_secs(3600)).is_empty());
        assert_eq!(r.evict_idle(Duration::ZERO), vec![a]);
        assert!(r.is_empty());
    }
}
