//! Seeds. Every random stream of the simulation is derived from the scenario's seed and a stream
//! name and index, never from a shared generator, so results do not depend on evaluation order or
//! thread count.

use rand::rngs::StdRng;
use rand::SeedableRng;

/// SplitMix64's finaliser: a bijective 64-bit mix.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A 64-bit key of a stream name.
pub fn stream_key(stream: &str) -> u64 {
    let mut h = mix(0x51_7EA4);
    for b in stream.bytes() {
        h = mix(h ^ b as u64);
    }
    h
}

/// A generator for stream `stream` (a short name such as "poses" or "noise") and item `index`.
pub fn stream(seed: u64, stream: &str, index: u64) -> StdRng {
    let mut h = mix(seed);
    for b in stream.bytes() {
        h = mix(h ^ b as u64);
    }
    StdRng::seed_from_u64(mix(h ^ mix(index)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: f64 = stream(1, "poses", 3).random();
        let b: f64 = stream(1, "poses", 3).random();
        let c: f64 = stream(1, "poses", 4).random();
        let d: f64 = stream(1, "noise", 3).random();
        let e: f64 = stream(2, "poses", 3).random();
        assert_eq!(a, b);
        assert!(a != c && a != d && a != e);
    }
}
