//! A cache of the rendered head's frames on disk, for runs that render the same frames again (a
//! suite run after another, the seeded-defect tests): opt in with `HANDEYE_FRAME_CACHE=DIR`.
//!
//! A frame is rendered and matched from what the world is (the robot, the world's configuration),
//! the true and believed parameters, the pose (readings, physical angles, grasp, distractor), the
//! seed and the frame's stream: the same inputs give the same disparities bit for bit. The key
//! hashes all of them, as their `Debug` text (which prints every number exactly), and the running
//! executable's own bytes, so a change to the code or to any input is a different key, never a
//! stale frame. Each entry is the crop's disparities as a 16-bit PNG (a VGA head's crop: about
//! 100 KB); a file that cannot be read is rendered again.

use crate::stereo::png::{decode_disparity, encode_disparity};
use crate::stereo::Disparity;
use std::path::PathBuf;
use std::sync::OnceLock;

/// 128 bits of hash of `text` on top of `base`: two independently keyed 64-bit lanes over the
/// bytes (a keyed FNV-1a step with SplitMix finalisation per 8-byte word). Not cryptographic: the
/// inputs are the project's own.
fn hash(base: (u64, u64), bytes: &[u8]) -> (u64, u64) {
    let (mut a, mut b) = base;
    for chunk in bytes.chunks(8) {
        let mut w = [0u8; 8];
        w[..chunk.len()].copy_from_slice(chunk);
        let x = u64::from_le_bytes(w) ^ (chunk.len() as u64) << 59;
        a = crate::base::rng::mix(a ^ x).wrapping_mul(0x0000_0100_0000_01B3);
        b = crate::base::rng::mix(b.rotate_left(23) ^ x ^ 0x5851_F42D_4C95_7F2D);
    }
    (crate::base::rng::mix(a), crate::base::rng::mix(b ^ a))
}

/// The running executable's identity (its bytes' hash), once per process.
fn exe() -> (u64, u64) {
    static EXE: OnceLock<(u64, u64)> = OnceLock::new();
    *EXE.get_or_init(|| {
        let bytes = std::env::current_exe()
            .and_then(std::fs::read)
            .unwrap_or_default();
        hash((0x4841_4E44, 0x4559_4531), &bytes)
    })
}

/// A world's frame cache.
#[derive(Clone, Debug)]
pub(crate) struct FrameCache {
    dir: PathBuf,
    world: (u64, u64),
}

impl FrameCache {
    /// The cache of a world described by `identity`, when `HANDEYE_FRAME_CACHE` names a
    /// directory (created if missing); None otherwise.
    pub(crate) fn from_env(identity: &str) -> Option<FrameCache> {
        FrameCache::in_dir(
            PathBuf::from(std::env::var_os("HANDEYE_FRAME_CACHE")?),
            identity,
        )
    }

    /// The cache of a world described by `identity` in `dir` (created if missing).
    pub(crate) fn in_dir(dir: PathBuf, identity: &str) -> Option<FrameCache> {
        std::fs::create_dir_all(&dir).ok()?;
        Some(FrameCache {
            dir,
            world: hash(exe(), identity.as_bytes()),
        })
    }

    fn path(&self, frame: &str) -> PathBuf {
        let (a, b) = hash(self.world, frame.as_bytes());
        self.dir.join(format!("{a:016x}{b:016x}.png"))
    }

    /// The frame's disparities if cached (of `width x height`, `invalid` for none).
    pub(crate) fn load(
        &self,
        frame: &str,
        width: usize,
        height: usize,
        invalid: i16,
    ) -> Option<Disparity> {
        let bytes = std::fs::read(self.path(frame)).ok()?;
        decode_disparity(&bytes, invalid)
            .ok()
            .filter(|d| d.width == width && d.height == height)
    }

    /// Stores a frame's disparities (best effort: a cache that cannot be written is no cache).
    pub(crate) fn store(&self, frame: &str, disp: &Disparity) {
        let Ok(bytes) = encode_disparity(disp) else {
            return;
        };
        let path = self.path(frame);
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        if std::fs::write(&tmp, bytes).is_ok() && std::fs::rename(&tmp, &path).is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
    }
}
