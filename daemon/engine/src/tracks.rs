//! Per-track history ring buffers in a fixed, preallocated table.

use std::collections::HashMap;

use glam::DVec2;
use hatn_types::AgentKind;

use crate::ring::Ring;
use crate::scene::routes::{PROJECTION_HISTORY, RouteTrail};

/// Past states kept per track: enough for `T_H` steps of model input plus online adaptation,
/// and what offline evaluation projects a route from ([`PROJECTION_HISTORY`]).
pub const HISTORY_CAP: usize = PROJECTION_HISTORY;

/// One past observation, map frame, f64.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HistoryPoint {
    pub stamp_ns: u64,
    pub pos: DVec2,
    pub vel: DVec2,
    pub yaw: f64,
}

/// A fixed-capacity ring of the newest [`HISTORY_CAP`] points, and the trail of every point
/// since the track (re)started, for route inference.
#[derive(Debug, Clone, Default)]
pub struct History {
    points: Ring<HistoryPoint, HISTORY_CAP>,
    trail: RouteTrail,
}

impl History {
    pub fn push(&mut self, p: HistoryPoint) {
        self.points.push(p);
        self.trail.push(p.pos);
    }

    pub fn clear(&mut self) {
        self.points.clear();
        self.trail.clear();
    }

    /// Where the track has driven since it (re)started.
    pub fn trail(&self) -> &RouteTrail {
        &self.trail
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The point `k` steps before the newest (`k = 0`: newest).
    pub fn back(&self, k: usize) -> Option<&HistoryPoint> {
        self.points.back(k)
    }

    pub fn latest(&self) -> Option<&HistoryPoint> {
        self.back(0)
    }

    /// Newest first.
    pub fn iter_back(&self) -> impl Iterator<Item = &HistoryPoint> + '_ {
        self.points.iter_back()
    }
}

/// What the engine knows about one live agent, from the snapshots so far (a recorded track is
/// [`crate::data::Track`]).
#[derive(Debug, Clone, Default)]
pub struct TrackedAgent {
    pub id: u32,
    pub kind: u8,
    pub length: f64,
    pub width: f64,
    pub history: History,
    pub first_seen_ns: u64,
    pub last_seen_ns: u64,
    /// Whether the slot holds a live track.
    pub active: bool,
}

impl TrackedAgent {
    pub fn agent_kind(&self) -> AgentKind {
        AgentKind::from_u8(self.kind)
    }
}

/// Fixed table of track slots, one [`TrackedAgent`] each; an agent keeps its slot until
/// forgotten.
pub struct AgentTable {
    slots: Vec<TrackedAgent>,
    index: HashMap<u32, usize>,
    free: Vec<usize>,
}

impl AgentTable {
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            slots: vec![TrackedAgent::default(); capacity],
            // Twice the capacity so inserts never grow it.
            index: HashMap::with_capacity(capacity * 2),
            free: (0..capacity).rev().collect(),
        }
    }

    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    pub fn active(&self) -> usize {
        self.index.len()
    }

    pub fn slots(&self) -> &[TrackedAgent] {
        &self.slots
    }

    pub fn slot(&self, i: usize) -> &TrackedAgent {
        &self.slots[i]
    }

    pub fn slot_of(&self, id: u32) -> Option<usize> {
        self.index.get(&id).copied()
    }

    /// The slot of `id`, assigning a fresh one (evicting the longest-unseen track not seen at
    /// `now_ns` when full). Returns `(slot, is_new)`.
    pub fn slot_for(&mut self, id: u32, now_ns: u64) -> (usize, bool) {
        if let Some(&s) = self.index.get(&id) {
            return (s, false);
        }
        let s = match self.free.pop() {
            Some(s) => s,
            None => {
                let victim = self
                    .slots
                    .iter()
                    .enumerate()
                    .filter(|(_, t)| t.active && t.last_seen_ns < now_ns)
                    .min_by_key(|(_, t)| t.last_seen_ns)
                    .map(|(i, _)| i)
                    // Cannot happen (capacity >= MAX_AGENTS); reuse slot 0 rather than panic.
                    .unwrap_or(0);
                let old = self.slots[victim].id;
                self.index.remove(&old);
                victim
            }
        };
        let t = &mut self.slots[s];
        t.id = id;
        t.active = true;
        t.history.clear();
        t.first_seen_ns = now_ns;
        t.last_seen_ns = now_ns;
        self.index.insert(id, s);
        (s, true)
    }

    pub fn slot_mut(&mut self, i: usize) -> &mut TrackedAgent {
        &mut self.slots[i]
    }

    /// Forgets tracks unseen since before `cutoff_ns`; returns how many.
    pub fn forget_unseen_before(&mut self, cutoff_ns: u64) -> usize {
        let mut n = 0;
        for (i, t) in self.slots.iter_mut().enumerate() {
            if t.active && t.last_seen_ns < cutoff_ns {
                t.active = false;
                self.index.remove(&t.id);
                self.free.push(i);
                n += 1;
            }
        }
        n
    }

    pub fn clear(&mut self) {
        for t in &mut self.slots {
            t.active = false;
        }
        self.index.clear();
        self.free.clear();
        self.free.extend((0..self.slots.len()).rev());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(t: u64) -> HistoryPoint {
        HistoryPoint {
            stamp_ns: t,
            ..Default::default()
        }
    }

    #[test]
    fn ring_keeps_newest() {
        let mut h = History::default();
        assert!(h.latest().is_none());
        for t in 0..40 {
            h.push(pt(t));
        }
        assert_eq!(h.len(), HISTORY_CAP);
        assert_eq!(h.latest().unwrap().stamp_ns, 39);
        assert_eq!(
            h.back(HISTORY_CAP - 1).unwrap().stamp_ns,
            40 - HISTORY_CAP as u64
        );
        assert!(h.back(HISTORY_CAP).is_none());
        let v: Vec<u64> = h.iter_back().take(3).map(|p| p.stamp_ns).collect();
        assert_eq!(v, vec![39, 38, 37]);
    }

    #[test]
    fn table_assigns_forgets_and_evicts() {
        let mut t = AgentTable::new(2);
        let (a, new_a) = t.slot_for(10, 1);
        assert!(new_a);
        assert_eq!(t.slot_for(10, 2), (a, false));
        t.slot_mut(a).last_seen_ns = 2;
        let (b, _) = t.slot_for(11, 3);
        t.slot_mut(b).last_seen_ns = 3;
        // Full: 12 evicts the longest unseen (10).
        let (c, new_c) = t.slot_for(12, 4);
        assert!(new_c);
        assert_eq!(c, a);
        assert!(t.slot_of(10).is_none());
        assert_eq!(t.forget_unseen_before(4), 1);
        assert!(t.slot_of(11).is_none());
        assert_eq!(t.active(), 1);
    }
}
