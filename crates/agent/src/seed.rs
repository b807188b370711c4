//! Seeds derived from the master seed and the indices of a task.
//!
//! Every random draw of an experiment comes from a generator seeded with
//! [`derive_seed`]`(master, tag, repeat, phase, episode)`, so a result never
//! depends on which worker ran it or in which order: bit-identical output for
//! any thread count.

/// One SplitMix64 output step (Steele, Lea & Flood 2014): a bijective mixer
/// whose output bits all depend on every input bit.
pub fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a hash of a label, so string tags can enter the seed mix.
pub fn tag_hash(tag: &str) -> u64 {
    tag.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The seed of one episode (or of one repeat's agent, with `episode = u64::MAX`).
///
/// `tag` names the experiment (`"baseline"`, `"sweep"`, `"train"`...), `phase`
/// the part of it (`"select"`, `"train"`, `"test"`...). Each field is folded in
/// with a SplitMix64 step, so nearby indices give unrelated seeds.
pub fn derive_seed(master: u64, tag: &str, repeat: u64, phase: &str, episode: u64) -> u64 {
    [tag_hash(tag), repeat, tag_hash(phase), episode]
        .iter()
        .fold(splitmix64(master), |h, &x| splitmix64(h ^ x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_reference_values() {
        // First outputs of the reference SplitMix64 generator seeded with 0:
        // state advances by the golden gamma before mixing.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn derived_seeds_differ_in_every_field() {
        let base = derive_seed(0, "train", 0, "train", 0);
        assert_eq!(base, derive_seed(0, "train", 0, "train", 0));
        let others = [
            derive_seed(1, "train", 0, "train", 0),
            derive_seed(0, "sweep", 0, "train", 0),
            derive_seed(0, "train", 1, "train", 0),
            derive_seed(0, "train", 0, "test", 0),
            derive_seed(0, "train", 0, "train", 1),
        ];
        for o in others {
            assert_ne!(o, base);
        }
    }
}
