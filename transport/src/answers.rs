//! One wake-up of the world per tick: the answers of a tick are counted in
//! one shared word, and only the answer that completes the tick notifies.
//!
//! Before it announces tick k, the world stores k, whether the localizer is
//! expected and how many agents are (the live ones). Each answerer, after it
//! has published its answer, takes itself off the word with a
//! compare-and-swap; the one that leaves nothing pending sends the `done`
//! notification. The word is a wake-up aggregator, not the truth: the world
//! still decides from the command samples whether everyone answered. So a
//! surplus or early wake-up costs one look, and a missing one (an answerer
//! that dies between its sample and its count) costs the world's liveness
//! timeout, as a hung process does.
//!
//! The word lives in a POSIX shared memory object of its own, named with the
//! run's prefix (so the run's cleanup removes it). iceoryx2 0.10's samples
//! are read-only for subscribers and its blackboard has a single writer, so
//! a many-writer atomic needs a segment of its own.
//!
//! Over a process-local service ([`PortService::PROCESS_LOCAL`]) every
//! answerer is in the world's process, so the word is an `Arc` of that
//! process, found by the run's name in a registry of this process: nothing
//! reaches `/dev/shm`, as nothing of the service itself does.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, Weak};

use iceoryx2::prelude::{FileName, SemanticString};
use iceoryx2_bb_posix::shared_memory::{
    AccessMode, CreationMode, Permission, SharedMemory, SharedMemoryBuilder,
};

use crate::run::RunId;
use crate::services::PortService;

/// Who answers a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Answerer {
    Localizer,
    Agent,
}

/// What an answer did to the tick's count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Counted {
    /// Others are still pending: nobody needs waking.
    Pending,
    /// This answer completed the tick (or found nothing pending for it, a
    /// surplus answer): wake the world.
    Last,
    /// The word is for another tick (the world moved on): a late answer.
    Stale,
}

// tick (low 32 bits) | localizer pending (1 bit) | agents pending (31 bits)
const TICK_SHIFT: u32 = 32;
const LOCALIZER_BIT: u64 = 1 << 31;
const AGENTS_MASK: u64 = LOCALIZER_BIT - 1;

fn pack(tick: u64, localizer: bool, agents: usize) -> u64 {
    ((tick & 0xffff_ffff) << TICK_SHIFT)
        | if localizer { LOCALIZER_BIT } else { 0 }
        | (agents as u64 & AGENTS_MASK)
}

fn tick_of(word: u64) -> u64 {
    word >> TICK_SHIFT
}

/// Takes `who` off `word` for `tick`: the new word and what it means.
fn take(word: u64, tick: u64, who: Answerer) -> (u64, Counted) {
    if tick_of(word) != tick & 0xffff_ffff {
        return (word, Counted::Stale);
    }
    let next = match who {
        Answerer::Localizer if word & LOCALIZER_BIT != 0 => word & !LOCALIZER_BIT,
        Answerer::Agent if word & AGENTS_MASK != 0 => word - 1,
        // Nothing of this kind pending: a surplus answer wakes the world
        // rather than risk leaving it waiting.
        _ => return (word, Counted::Last),
    };
    let counted = match next & (LOCALIZER_BIT | AGENTS_MASK) {
        0 => Counted::Last,
        _ => Counted::Pending,
    };
    (next, counted)
}

/// The shared word. Created (and removed on drop) by the world, opened by
/// the answerers.
pub(crate) enum AnswerCount {
    Shared(Box<SharedMemory>),
    /// The world holds the strong reference, the registry a weak one: once
    /// the world is gone, answerers find nothing, as with the shared object.
    ProcessLocal(Arc<AtomicU64>),
}

// SAFETY: the mapping is only ever accessed through the `AtomicU64` at its
// start (see `word`), which is safe to share between threads; the mapping
// itself is created and unmapped by its owner alone.
unsafe impl Send for AnswerCount {}
// SAFETY: as above.
unsafe impl Sync for AnswerCount {}

fn name(run: &RunId) -> Option<FileName> {
    FileName::new(format!("{}answers", run.shm_prefix()).as_bytes()).ok()
}

/// The process-local words, by run.
fn local_words() -> &'static Mutex<HashMap<String, Weak<AtomicU64>>> {
    static WORDS: OnceLock<Mutex<HashMap<String, Weak<AtomicU64>>>> = OnceLock::new();
    WORDS.get_or_init(|| Mutex::new(HashMap::new()))
}

impl AnswerCount {
    /// The world's end: a fresh word (a stale one from a crashed run with
    /// the same id is replaced), owned and removed with the world.
    pub fn create<S: PortService>(run: &RunId) -> Result<Self, String> {
        if S::PROCESS_LOCAL {
            let word = Arc::new(AtomicU64::new(0));
            let mut words = local_words().lock().unwrap_or_else(|p| p.into_inner());
            // Runs that ended leave dead entries: drop them here.
            words.retain(|_, w| w.strong_count() > 0);
            words.insert(run.shm_prefix(), Arc::downgrade(&word));
            return Ok(Self::ProcessLocal(word));
        }
        let name = name(run).ok_or("the answer count's name is not a valid file name")?;
        let shm = SharedMemoryBuilder::new(&name)
            .creation_mode(CreationMode::PurgeAndCreate)
            .size(std::mem::size_of::<AtomicU64>())
            .permission(Permission::OWNER_READ_WRITE)
            .zero_memory(true)
            .has_ownership(true)
            .create()
            .map_err(|e| format!("cannot create the answer count: {e:?}"))?;
        Self::checked(shm)
    }

    /// An answerer's end; `None` while the world has not created it.
    pub fn open<S: PortService>(run: &RunId) -> Option<Self> {
        if S::PROCESS_LOCAL {
            let words = local_words().lock().unwrap_or_else(|p| p.into_inner());
            return words
                .get(&run.shm_prefix())
                .and_then(Weak::upgrade)
                .map(Self::ProcessLocal);
        }
        let shm = SharedMemoryBuilder::new(&name(run)?)
            .open_existing(AccessMode::ReadWrite)
            .ok()?;
        Self::checked(shm).ok()
    }

    fn checked(shm: SharedMemory) -> Result<Self, String> {
        let aligned = (shm.base_address().as_ptr() as usize)
            .is_multiple_of(std::mem::align_of::<AtomicU64>());
        if shm.size() < std::mem::size_of::<AtomicU64>() || !aligned {
            return Err(format!(
                "the answer count's segment is {} bytes",
                shm.size()
            ));
        }
        Ok(Self::Shared(Box::new(shm)))
    }

    fn word(&self) -> &AtomicU64 {
        match self {
            // SAFETY: `checked` made sure the mapping holds an aligned u64;
            // it lives as long as `self`, and every process touches it
            // atomically.
            Self::Shared(shm) => unsafe { &*shm.base_address().as_ptr().cast::<AtomicU64>() },
            Self::ProcessLocal(word) => word,
        }
    }

    /// World: tick `tick` expects the localizer (if `localizer`) and
    /// `agents` agents. Stored before the tick is announced.
    pub fn expect(&self, tick: u64, localizer: bool, agents: usize) {
        self.word()
            .store(pack(tick, localizer, agents), Ordering::Release);
    }

    /// Whether the localizer has answered `tick` (or was not expected).
    pub fn localizer_answered(&self, tick: u64) -> bool {
        let word = self.word().load(Ordering::Acquire);
        tick_of(word) == tick & 0xffff_ffff && word & LOCALIZER_BIT == 0
    }

    /// An answerer: takes itself off `tick`'s count.
    pub fn answer(&self, tick: u64, who: Answerer) -> Counted {
        let mut counted = Counted::Stale;
        let _ = self
            .word()
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |word| {
                let (next, c) = take(word, tick, who);
                counted = c;
                (next != word).then_some(next)
            });
        counted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::{Ipc, Local};

    #[test]
    fn only_the_answer_that_completes_the_tick_is_last() {
        let mut word = pack(7, true, 2);
        let mut seen = Vec::new();
        for who in [Answerer::Agent, Answerer::Localizer, Answerer::Agent] {
            let (next, c) = take(word, 7, who);
            word = next;
            seen.push(c);
        }
        assert_eq!(seen, [Counted::Pending, Counted::Pending, Counted::Last]);
        // A surplus answer still wakes the world; another tick's does not.
        assert_eq!(take(word, 7, Answerer::Agent).1, Counted::Last);
        assert_eq!(take(word, 6, Answerer::Agent), (word, Counted::Stale));
    }

    #[test]
    fn the_shared_word_counts_across_handles() {
        let run = RunId::unique("answers");
        let world = AnswerCount::create::<Ipc>(&run).unwrap();
        let agent = AnswerCount::open::<Ipc>(&run).expect("open the world's word");
        world.expect(3, true, 1);
        assert!(!world.localizer_answered(3));
        assert_eq!(agent.answer(3, Answerer::Localizer), Counted::Pending);
        assert!(world.localizer_answered(3));
        assert_eq!(agent.answer(2, Answerer::Agent), Counted::Stale);
        assert_eq!(agent.answer(3, Answerer::Agent), Counted::Last);
        drop(agent);
        drop(world);
        assert!(
            AnswerCount::open::<Ipc>(&run).is_none(),
            "the world removes it"
        );
    }

    #[test]
    fn the_process_local_word_counts_across_handles_and_goes_with_the_world() {
        let run = RunId::unique("answers-local");
        let world = AnswerCount::create::<Local>(&run).unwrap();
        let agent = AnswerCount::open::<Local>(&run).expect("open the world's word");
        assert!(
            AnswerCount::open::<Ipc>(&run).is_none(),
            "nothing in shared memory"
        );
        world.expect(5, false, 2);
        assert_eq!(agent.answer(5, Answerer::Agent), Counted::Pending);
        assert_eq!(agent.answer(5, Answerer::Agent), Counted::Last);
        drop(agent);
        drop(world);
        assert!(
            AnswerCount::open::<Local>(&run).is_none(),
            "gone with the world"
        );
    }
}
