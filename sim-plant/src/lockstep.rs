//! The lockstep barrier: which agents the plant waits for, and what each
//! answered.
//!
//! Each control tick the plant sends every member a sensor frame and
//! advances the physics only when every member has answered that tick, or
//! when the tick's deadline passed. A member that misses the deadline is
//! counted in `missed_ticks` and its last command is held. A member that
//! misses [`Barrier::drop_after`] consecutive ticks is suspended (frozen
//! process) until it answers again; one whose liveliness token disappears
//! leaves. Pure bookkeeping: the node supplies time and messages.

use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq)]
pub struct Member<C> {
    /// Last command received (held when a tick is missed).
    pub command: C,
    answered: Option<u64>,
    pub missed_ticks: u64,
    consecutive_missed: u32,
    pub suspended: bool,
}

#[derive(Debug, Clone)]
pub struct Barrier<C> {
    members: BTreeMap<u32, Member<C>>,
    /// Consecutive misses after which a member no longer holds up the barrier.
    pub drop_after: u32,
}

impl<C: Clone> Barrier<C> {
    pub fn new(drop_after: u32) -> Self {
        Self {
            members: BTreeMap::new(),
            drop_after,
        }
    }

    /// Add an agent (idempotent) with its initial command.
    pub fn join(&mut self, id: u32, initial: C) -> bool {
        if self.members.contains_key(&id) {
            return false;
        }
        self.members.insert(
            id,
            Member {
                command: initial,
                answered: None,
                missed_ticks: 0,
                consecutive_missed: 0,
                suspended: false,
            },
        );
        true
    }

    pub fn leave(&mut self, id: u32) -> Option<Member<C>> {
        self.members.remove(&id)
    }

    pub fn contains(&self, id: u32) -> bool {
        self.members.contains_key(&id)
    }

    pub fn ids(&self) -> Vec<u32> {
        self.members.keys().copied().collect()
    }

    pub fn member(&self, id: u32) -> Option<&Member<C>> {
        self.members.get(&id)
    }

    pub fn len(&self) -> usize {
        self.members.len()
    }

    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Record `id`'s answer to `tick` while `current` is the open tick.
    /// Late answers (for an older tick) are ignored and reported `false`.
    pub fn answer(&mut self, id: u32, tick: u64, current: u64, command: C) -> bool {
        let Some(m) = self.members.get_mut(&id) else {
            return false;
        };
        if tick != current {
            return false;
        }
        m.command = command;
        m.answered = Some(tick);
        m.consecutive_missed = 0;
        m.suspended = false;
        true
    }

    /// Every non-suspended member answered `tick`.
    pub fn complete(&self, tick: u64) -> bool {
        self.members
            .values()
            .all(|m| m.suspended || m.answered == Some(tick))
    }

    /// Close `tick`: count misses; return the ids that missed it.
    pub fn close(&mut self, tick: u64) -> Vec<u32> {
        let mut missed = Vec::new();
        for (id, m) in self.members.iter_mut() {
            if m.answered != Some(tick) {
                m.missed_ticks += 1;
                m.consecutive_missed += 1;
                if m.consecutive_missed >= self.drop_after {
                    m.suspended = true;
                }
                missed.push(*id);
            }
        }
        missed
    }

    pub fn commands(&self) -> impl Iterator<Item = (u32, &C)> {
        self.members.iter().map(|(id, m)| (*id, &m.command))
    }

    pub fn total_missed(&self) -> u64 {
        self.members.values().map(|m| m.missed_ticks).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_for_every_member_and_holds_missing_commands() {
        let mut b = Barrier::new(3);
        b.join(1, 0.0);
        b.join(2, 0.0);
        assert!(!b.join(2, 5.0), "joining twice is a no-op");
        assert!(!b.complete(0));
        assert!(b.answer(1, 0, 0, 1.0));
        assert!(!b.complete(0));
        assert!(b.answer(2, 0, 0, 2.0));
        assert!(b.complete(0));
        assert!(b.close(0).is_empty());
        // tick 1: agent 2 misses; its command is held
        assert!(b.answer(1, 1, 1, 1.5));
        assert_eq!(b.close(1), vec![2]);
        assert_eq!(b.member(2).unwrap().command, 2.0);
        assert_eq!(b.member(2).unwrap().missed_ticks, 1);
        // a late answer for tick 1 during tick 2 is ignored
        assert!(!b.answer(2, 1, 2, 9.0));
        assert_eq!(b.member(2).unwrap().command, 2.0);
    }

    #[test]
    fn frozen_member_is_suspended_then_readmitted() {
        let mut b = Barrier::new(2);
        b.join(1, ());
        b.join(7, ());
        for tick in 0..2 {
            b.answer(1, tick, tick, ());
            b.close(tick);
        }
        assert!(b.member(7).unwrap().suspended);
        b.answer(1, 2, 2, ());
        assert!(
            b.complete(2),
            "a suspended member does not hold up the barrier"
        );
        b.close(2);
        b.answer(7, 3, 3, ());
        assert!(!b.member(7).unwrap().suspended);
        assert_eq!(b.total_missed(), 3);
        b.leave(7);
        assert_eq!(b.ids(), vec![1]);
    }
}
