//! Probabilistic occupancy maps (paper §3.1; notes §6.1-6.2): OctoMap's sensor model (log-odds,
//! hit 0.7, miss 0.4, clamping 0.12-0.97) on a hashed sparse voxel grid of one resolution,
//! with free space by 3D DDA ray casting from the sensor to each endpoint. As in OctoMap's
//! `insertPointCloud`, every voxel is updated at most once per scan and an endpoint's voxel is
//! never cleared by another ray of the same scan.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Point3;

/// Probability of a hit being occupied (OctoMap default).
pub const PROB_HIT: f64 = 0.7;
/// Probability of occupancy after a miss (OctoMap default).
pub const PROB_MISS: f64 = 0.4;
/// Clamping of the occupancy probability (OctoMap defaults).
pub const CLAMP_MIN: f64 = 0.12;
/// Upper clamp of the occupancy probability.
pub const CLAMP_MAX: f64 = 0.97;

fn logit(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}

/// A fast hasher for voxel keys (three i32 mixed by multiplication).
#[derive(Default)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_i32(&mut self, v: i32) {
        self.0 = (self.0.rotate_left(21) ^ (v as u32 as u64)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

type Build = BuildHasherDefault<KeyHasher>;

/// Largest bounding box of one scan's rays deduplicated with a dense bitmap (64 M voxels).
const MAX_DENSE_CELLS: usize = 1 << 26;
/// Integer voxel coordinates.
pub type Key = [i32; 3];

/// The largest voxel coordinate a key holds (2^24).
const KEY_LIMIT: i32 = 1 << 24;

/// Side of a voxel block, voxels: the map hashes 8^3 blocks and indexes voxels inside them.
const BLOCK: i32 = 8;
const BLOCK_CELLS: usize = (BLOCK * BLOCK * BLOCK) as usize;
/// Log-odds of a voxel never updated.
const UNKNOWN: f32 = f32::NAN;

fn split(k: Key) -> (Key, usize) {
    let b = k.map(|v| v.div_euclid(BLOCK));
    let l = k.map(|v| v.rem_euclid(BLOCK) as usize);
    (b, (l[0] * BLOCK as usize + l[1]) * BLOCK as usize + l[2])
}

/// One occupancy map of a fixed resolution (world frame, metres): log-odds in hashed blocks
/// of 8^3 voxels (NaN = unknown).
#[derive(Debug, Clone)]
pub struct OccupancyMap {
    /// Voxel side, metres.
    pub resolution: f64,
    index: HashMap<Key, usize, Build>,
    blocks: Vec<[f32; BLOCK_CELLS]>,
    /// The smallest box of block keys holding every block (inclusive; `min > max` when empty):
    /// most look-ups of an object's map fall outside it and skip the hash.
    block_bounds: (Key, Key),
    /// The block of the last update, a cache for spatially coherent updates.
    last: Option<(Key, usize)>,
    hit: f32,
    miss: f32,
    min: f32,
    max: f32,
}

impl OccupancyMap {
    /// An empty map of `resolution` metres per voxel.
    pub fn new(resolution: f64) -> Self {
        Self {
            resolution,
            index: HashMap::default(),
            blocks: Vec::new(),
            block_bounds: ([i32::MAX; 3], [i32::MIN; 3]),
            last: None,
            hit: logit(PROB_HIT),
            miss: logit(PROB_MISS),
            min: logit(CLAMP_MIN),
            max: logit(CLAMP_MAX),
        }
    }

    /// The voxel holding `p`; coordinates beyond `KEY_LIMIT` voxels (167 km at 1 cm) are held
    /// at the limit, so that key arithmetic cannot overflow whatever pose a caller passes.
    pub fn key(&self, p: &Point3<f64>) -> Key {
        let k = |v: f64| {
            let v = (v / self.resolution).floor();
            if v.is_nan() {
                0
            } else {
                v.clamp(-KEY_LIMIT as f64, KEY_LIMIT as f64) as i32
            }
        };
        [k(p.x), k(p.y), k(p.z)]
    }

    /// The centre of voxel `k`.
    pub fn centre(&self, k: &Key) -> Point3<f64> {
        Point3::new(
            (k[0] as f64 + 0.5) * self.resolution,
            (k[1] as f64 + 0.5) * self.resolution,
            (k[2] as f64 + 0.5) * self.resolution,
        )
    }

    /// Number of known voxels.
    pub fn len(&self) -> usize {
        self.blocks
            .iter()
            .map(|b| b.iter().filter(|v| !v.is_nan()).count())
            .sum()
    }

    /// Whether no voxel has been observed.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn log_odds(&self, k: Key) -> Option<f32> {
        let (b, i) = split(k);
        let (lo, hi) = &self.block_bounds;
        if (0..3).any(|a| b[a] < lo[a] || b[a] > hi[a]) {
            return None;
        }
        let v = self.blocks[*self.index.get(&b)?][i];
        (!v.is_nan()).then_some(v)
    }

    /// Occupancy probability of the voxel holding `p`, `None` when unknown.
    pub fn probability(&self, p: &Point3<f64>) -> Option<f64> {
        self.log_odds(self.key(p))
            .map(|l| 1.0 - 1.0 / (1.0 + (l as f64).exp()))
    }

    /// Whether the clamped maximum is reached (at least five net hits with the defaults).
    pub fn is_certain(&self, p: &Point3<f64>) -> bool {
        self.log_odds(self.key(p))
            .is_some_and(|l| l >= self.max - 1e-4)
    }

    fn update(&mut self, k: Key, delta: f32) {
        let (b, i) = split(k);
        let slot = match self.last {
            Some((lb, s)) if lb == b => s,
            _ => {
                let next = self.blocks.len();
                let s = *self.index.entry(b).or_insert(next);
                if s == next {
                    self.blocks.push([UNKNOWN; BLOCK_CELLS]);
                    let (lo, hi) = &mut self.block_bounds;
                    for a in 0..3 {
                        lo[a] = lo[a].min(b[a]);
                        hi[a] = hi[a].max(b[a]);
                    }
                }
                self.last = Some((b, s));
                s
            }
        };
        let v = &mut self.blocks[slot][i];
        let old = if v.is_nan() { 0.0 } else { *v };
        *v = (old + delta).clamp(self.min, self.max);
    }

    /// Integrates one scan: `endpoints` are marked occupied; with `free_rays`, the voxels the
    /// rays from `origin` cross before their endpoint are marked free.
    pub fn insert_scan(
        &mut self,
        origin: &Point3<f64>,
        endpoints: &[Point3<f64>],
        free_rays: bool,
    ) {
        let occupied: HashSet<Key, Build> = endpoints.iter().map(|p| self.key(p)).collect();
        if free_rays {
            let mut free: HashSet<Key, Build> = HashSet::default();
            for p in endpoints {
                self.cast(origin, p, &mut |k| {
                    if !occupied.contains(&k) {
                        free.insert(k);
                    }
                });
            }
            for k in free {
                self.update(k, self.miss);
            }
        }
        for k in occupied {
            self.update(k, self.hit);
        }
    }

    /// Integrates one scan with separate ray ends: `occupied` endpoints are hits; every voxel the
    /// rays from `origin` to `rays` cross, and the end voxels of `rays`, are misses unless they
    /// hold an occupied endpoint. (The background map: rays to every point, hits only for
    /// background points.)
    /// With `band`, only the last `band` metres of each ray are cast (free space near surfaces,
    /// where the object grids query it).
    pub fn insert_rays(
        &mut self,
        origin: &Point3<f64>,
        occupied: &[Point3<f64>],
        rays: &[Point3<f64>],
        band: Option<f64>,
    ) {
        // Points (and origins) beyond the keys' range are left out: their keys are held at the
        // limit, and a ray cast between held keys would leave the box of its endpoints.
        let in_range = |p: &Point3<f64>| {
            p.iter()
                .all(|c| (c / self.resolution).abs() < f64::from(KEY_LIMIT - 2))
        };
        if !in_range(origin) {
            return;
        }
        let hits: HashSet<Key, Build> = occupied
            .iter()
            .filter(|p| in_range(p))
            .map(|p| self.key(p))
            .collect();
        let segments: Vec<(Point3<f64>, Point3<f64>)> = rays
            .iter()
            .filter(|p| in_range(p))
            .map(|p| {
                let d = p - origin;
                let len = d.norm();
                let start = match band {
                    Some(b) if len > b => p - d * (b / len),
                    _ => *origin,
                };
                (start, *p)
            })
            .collect();
        // The voxels the segments cross, deduplicated in a dense bitmap over their bounding box
        // (a hash set costs several times more per visit).
        let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
        for (a, b) in &segments {
            for k in [self.key(a), self.key(b)] {
                for i in 0..3 {
                    lo[i] = lo[i].min(k[i] - 1);
                    hi[i] = hi[i].max(k[i] + 1);
                }
            }
        }
        let mut free: Vec<Key> = Vec::new();
        let dims = [0, 1, 2].map(|i| (hi[i] - lo[i] + 1).max(0) as usize);
        let cells = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
        let mut mark = |k: Key, seen: &mut dyn FnMut(Key) -> bool| {
            if seen(k) && !hits.contains(&k) {
                free.push(k);
            }
        };
        if !segments.is_empty() && cells <= MAX_DENSE_CELLS {
            let mut bitmap = vec![false; cells];
            let index = |k: Key| {
                ((k[0] - lo[0]) as usize * dims[1] + (k[1] - lo[1]) as usize) * dims[2]
                    + (k[2] - lo[2]) as usize
            };
            let mut seen = |k: Key| {
                let i = index(k);
                !std::mem::replace(&mut bitmap[i], true)
            };
            for (a, b) in &segments {
                self.cast(a, b, &mut |k| mark(k, &mut seen));
                mark(self.key(b), &mut seen);
            }
        } else {
            let mut set: HashSet<Key, Build> = HashSet::default();
            let mut seen = |k: Key| set.insert(k);
            for (a, b) in &segments {
                self.cast(a, b, &mut |k| mark(k, &mut seen));
                mark(self.key(b), &mut seen);
            }
        }
        for k in free {
            self.update(k, self.miss);
        }
        for k in hits {
            self.update(k, self.hit);
        }
    }

    /// Marks `points` free (one update per voxel), without rays.
    pub fn insert_free(&mut self, points: &[Point3<f64>]) {
        let keys: HashSet<Key, Build> = points.iter().map(|p| self.key(p)).collect();
        for k in keys {
            self.update(k, self.miss);
        }
    }

    /// Visits the voxels from `a` to `b`, excluding `b`'s (Amanatides & Woo 3D DDA).
    pub fn cast(&self, a: &Point3<f64>, b: &Point3<f64>, f: &mut impl FnMut(Key)) {
        let r = self.resolution;
        let mut k = self.key(a);
        let end = self.key(b);
        let d = b - a;
        let mut step = [0i32; 3];
        let mut t_max = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for i in 0..3 {
            if d[i] > 0.0 {
                step[i] = 1;
                t_max[i] = ((k[i] as f64 + 1.0) * r - a[i]) / d[i];
                t_delta[i] = r / d[i];
            } else if d[i] < 0.0 {
                step[i] = -1;
                t_max[i] = (k[i] as f64 * r - a[i]) / d[i];
                t_delta[i] = -r / d[i];
            }
        }
        // At most as many steps as voxels along the ray (guards against rounding loops).
        let limit = (0..3).map(|i| (end[i] - k[i]).unsigned_abs()).sum::<u32>() + 3;
        for _ in 0..limit {
            if k == end {
                return;
            }
            f(k);
            let i = if t_max[0] < t_max[1] {
                if t_max[0] < t_max[2] { 0 } else { 2 }
            } else if t_max[1] < t_max[2] {
                1
            } else {
                2
            };
            if t_max[i] > 1.0 {
                return;
            }
            k[i] += step[i];
            t_max[i] += t_delta[i];
        }
    }

    /// Centres of the voxels at or above `threshold` probability.
    pub fn occupied_centres(&self, threshold: f64) -> Vec<Point3<f64>> {
        let l = logit(threshold);
        let mut out = Vec::new();
        for (b, &slot) in &self.index {
            for (i, &v) in self.blocks[slot].iter().enumerate() {
                if v >= l {
                    let n = BLOCK as usize;
                    let k = [
                        b[0] * BLOCK + (i / (n * n)) as i32,
                        b[1] * BLOCK + ((i / n) % n) as i32,
                        b[2] * BLOCK + (i % n) as i32,
                    ];
                    out.push(self.centre(&k));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera placed absurdly far away (a damaged pose: 10^12 m) once indexed the ray bitmap
    /// out of bounds (keys saturated at i32::MAX, then wrapped): now keys are held at the limit
    /// and the rays are integrated without a panic.
    #[test]
    fn an_absurd_camera_translation_does_not_panic() {
        let mut m = OccupancyMap::new(0.01);
        let origin = Point3::new(1e12, -1e12, 0.0);
        let points = [
            Point3::new(1e12, -1e12, 0.5),
            Point3::new(1e12 + 0.1, -1e12, 0.6),
        ];
        m.insert_rays(&origin, &points, &points, Some(0.2));
        m.insert_scan(&origin, &points, true);
        assert!(!m.is_empty());
        assert_eq!(
            m.key(&Point3::new(f64::NAN, 1e300, -1e300)),
            [0, KEY_LIMIT, -KEY_LIMIT]
        );
    }

    /// The block-bounds shortcut of the look-ups: hits spread over blocks on both sides of zero
    /// (negative keys round down), every voxel of a box around them queried: known exactly at
    /// the hit voxels, unknown elsewhere, also just beyond the box of blocks.
    #[test]
    fn look_ups_know_exactly_the_updated_voxels_of_every_block() {
        let mut m = OccupancyMap::new(0.01);
        let hits: Vec<Key> = vec![
            [-17, 3, 40],
            [9, -9, -1],
            [0, 0, 0],
            [-1, -1, -1],
            [23, 15, -30],
        ];
        let points: Vec<Point3<f64>> = hits.iter().map(|k| m.centre(k)).collect();
        m.insert_scan(&Point3::new(0.0, 0.0, -5.0), &points, false);
        assert!(m.probability(&Point3::new(1.0, 1.0, 1.0)).is_none());
        for x in -30..=35 {
            for y in -20..=25 {
                for z in -40..=50 {
                    let k = [x, y, z];
                    let known = m.probability(&m.centre(&k)).is_some();
                    assert_eq!(known, hits.contains(&k), "voxel {k:?}");
                }
            }
        }
        assert!(
            OccupancyMap::new(0.01)
                .probability(&Point3::origin())
                .is_none()
        );
    }

    #[test]
    fn hits_free_and_clamping_follow_the_sensor_model() {
        let mut m = OccupancyMap::new(0.01);
        let origin = Point3::origin();
        let end = Point3::new(0.0, 0.0, 0.5);
        m.insert_scan(&origin, &[end], true);
        assert!((m.probability(&end).unwrap() - 0.7).abs() < 1e-6);
        let mid = Point3::new(0.0, 0.0, 0.25);
        assert!((m.probability(&mid).unwrap() - 0.4).abs() < 1e-6);
        assert!(
            m.probability(&Point3::new(0.0, 0.0, 0.6)).is_none(),
            "behind is unknown"
        );
        assert!(m.probability(&Point3::new(0.05, 0.0, 0.25)).is_none());
        // The ray crosses every voxel from the origin to the endpoint: 50 of them, endpoint excluded.
        assert_eq!(m.len(), 51);
        for _ in 0..10 {
            m.insert_scan(&origin, &[end], true);
        }
        assert!((m.probability(&end).unwrap() - CLAMP_MAX).abs() < 1e-4);
        assert!(m.is_certain(&end));
        assert!((m.probability(&mid).unwrap() - CLAMP_MIN).abs() < 1e-4);
    }

    #[test]
    fn dda_visits_a_connected_chain_to_the_endpoint() {
        let m = OccupancyMap::new(0.02);
        let (a, b) = (
            Point3::new(0.013, -0.031, 0.004),
            Point3::new(0.31, 0.22, 0.47),
        );
        let mut keys = Vec::new();
        m.cast(&a, &b, &mut |k| keys.push(k));
        assert_eq!(keys[0], m.key(&a));
        let last = *keys.last().unwrap();
        let end = m.key(&b);
        // Face neighbours all along, ending next to the endpoint's voxel.
        for w in keys.windows(2) {
            let d: i32 = (0..3).map(|i| (w[1][i] - w[0][i]).abs()).sum();
            assert_eq!(d, 1);
        }
        assert_eq!((0..3).map(|i| (end[i] - last[i]).abs()).sum::<i32>(), 1);
        assert!(!keys.contains(&end));
    }
}
