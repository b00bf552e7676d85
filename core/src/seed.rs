//! Seeding: every random stream is a pure function of its position.
//!
//! A stream is identified by `(seed, series, iteration, slot, purpose)` and derived with
//! SplitMix64 finalisers into a 256-bit ChaCha8 key. It never depends on the thread that
//! draws from it, on time or on the OS, so serial and parallel runs are bit-identical.

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// The generator behind every stream: ChaCha8, portable and reproducible across platforms.
pub type StreamRng = rand_chacha::ChaCha8Rng;

/// What a stream is used for, so two consumers at the same position never share draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Purpose {
    /// The explorer's draws for a proposal (e.g. ε ~ N(0, Σ)).
    Explore,
    /// A simulated task's own noise (sensor noise, disturbances).
    Task,
}

impl Purpose {
    fn tag(self) -> u64 {
        match self {
            Purpose::Explore => 0x45_58_50_4c, // "EXPL"
            Purpose::Task => 0x54_41_53_4b,    // "TASK"
        }
    }
}

/// The position of one random stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct StreamId {
    /// The run's master seed.
    pub seed: u64,
    /// Monte Carlo series index.
    pub series: u64,
    /// Iteration i (1-based).
    pub iteration: u64,
    /// Trial slot within the iteration (0 for one trial per iteration).
    pub slot: u64,
}

/// SplitMix64's output function: a bijective, well-mixing map of 64-bit words.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl StreamId {
    /// Seed 0, series 0, iteration 0, slot 0: the position of a one-off run outside any
    /// learner (`direx eval`, tests, benchmarks). Learners count iterations from 1, so no
    /// learner's stream is at this position.
    pub const ORIGIN: StreamId = StreamId {
        seed: 0,
        series: 0,
        iteration: 0,
        slot: 0,
    };

    /// The generator for this position and purpose.
    pub fn rng(self, purpose: Purpose) -> StreamRng {
        self.derive(&[self.series, self.iteration, self.slot, purpose.tag()])
    }

    /// The generator for this position, purpose and attempt: attempt 0 is
    /// [`rng`](Self::rng) itself; a proposal asked again after its predecessor at the same
    /// position was abandoned (a failed robot trial) draws from attempt 1, 2, …, so it is a
    /// fresh draw that is still a pure function of its position.
    pub fn rng_attempt(self, purpose: Purpose, attempt: u64) -> StreamRng {
        if attempt == 0 {
            return self.rng(purpose);
        }
        self.derive(&[
            self.series,
            self.iteration,
            self.slot,
            purpose.tag(),
            attempt,
        ])
    }

    /// ChaCha8 keyed by the seed and `words`, each folded in by SplitMix64 finalisers.
    fn derive(self, words: &[u64]) -> StreamRng {
        let mut h = mix(self.seed ^ 0x9e37_79b9_7f4a_7c15);
        for &word in words {
            h = mix(h ^ mix(word.wrapping_add(0x9e37_79b9_7f4a_7c15)));
        }
        let mut key = [0u8; 32];
        for (i, chunk) in key.chunks_exact_mut(8).enumerate() {
            chunk.copy_from_slice(&mix(h.wrapping_add(i as u64 + 1)).to_le_bytes());
        }
        StreamRng::from_seed(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn first(id: StreamId, p: Purpose) -> u64 {
        id.rng(p).next_u64()
    }

    #[test]
    fn same_position_same_stream_and_neighbours_differ() {
        let id = StreamId {
            seed: 1,
            series: 2,
            iteration: 3,
            slot: 0,
        };
        assert_eq!(first(id, Purpose::Explore), first(id, Purpose::Explore));
        let others = [
            StreamId { seed: 2, ..id },
            StreamId { series: 3, ..id },
            StreamId { iteration: 4, ..id },
            StreamId { slot: 1, ..id },
        ];
        let base = first(id, Purpose::Explore);
        for o in others {
            assert_ne!(base, first(o, Purpose::Explore), "{o:?}");
        }
        assert_ne!(base, first(id, Purpose::Task));
        // Swapping two coordinates must not collide either.
        let swapped = StreamId {
            series: 3,
            iteration: 2,
            ..id
        };
        assert_ne!(base, first(swapped, Purpose::Explore));
    }

    #[test]
    fn attempt_zero_is_the_plain_stream_and_later_attempts_differ() {
        let id = StreamId {
            seed: 1,
            series: 2,
            iteration: 3,
            slot: 0,
        };
        let base = first(id, Purpose::Explore);
        assert_eq!(base, id.rng_attempt(Purpose::Explore, 0).next_u64());
        let a1 = id.rng_attempt(Purpose::Explore, 1).next_u64();
        let a2 = id.rng_attempt(Purpose::Explore, 2).next_u64();
        assert_ne!(a1, base);
        assert_ne!(a2, base);
        assert_ne!(a1, a2);
        assert_eq!(a1, id.rng_attempt(Purpose::Explore, 1).next_u64());
        // An attempt must not alias the next slot's stream.
        assert_ne!(a1, first(StreamId { slot: 1, ..id }, Purpose::Explore));
    }

    /// Results already published (a seed in a paper, a results.json, a robot session) must
    /// reproduce with later versions: the derivation of a stream from its position is part
    /// of the interface, so its first words are pinned here.
    #[test]
    fn stream_derivation_is_stable_across_versions() {
        let id = StreamId {
            seed: 2024,
            series: 3,
            iteration: 17,
            slot: 2,
        };
        let words = [
            id.rng(Purpose::Explore).next_u64(),
            id.rng(Purpose::Task).next_u64(),
            id.rng_attempt(Purpose::Explore, 1).next_u64(),
            StreamId::ORIGIN.rng(Purpose::Explore).next_u64(),
        ];
        assert_eq!(
            words,
            [
                0xb795_de03_b26e_ea64,
                0x335a_a578_f43c_1f95,
                0xc8ac_aed6_6410_6ed2,
                0x9092_e2e7_2089_2181,
            ]
        );
    }
}
