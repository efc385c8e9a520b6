//! Exact-bits keys of Gaussian components and a cheap hasher for them, for the memo tables that
//! share work between bit-identical components (the particle maps of one vehicle hold most of
//! their components in common).

use crate::gaussian::Component;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// The exact bits of a component: weight, mean, and all four covariance entries (or, for
/// [`shape_key`], a zero in place of the weight). Two components with the same key are the same
/// value, so any pure function of the component may be shared between them (`-0.0` and `0.0`
/// differ, which only costs a duplicate entry).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) struct ComponentKey([u64; 7]);

impl std::hash::Hash for ComponentKey {
    /// Word by word: the array's own `Hash` would write its length and then the bytes.
    fn hash<H: Hasher>(&self, state: &mut H) {
        for &w in &self.0 {
            state.write_u64(w);
        }
    }
}

/// The key of the whole component.
pub(crate) fn key(c: &Component) -> ComponentKey {
    ComponentKey([
        c.weight.to_bits(),
        c.mean.x.to_bits(),
        c.mean.y.to_bits(),
        c.cov[(0, 0)].to_bits(),
        c.cov[(1, 0)].to_bits(),
        c.cov[(0, 1)].to_bits(),
        c.cov[(1, 1)].to_bits(),
    ])
}

/// The key of the component's Gaussian alone (mean and covariance), whatever its weight.
pub(crate) fn shape_key(c: &Component) -> ComponentKey {
    let mut k = key(c);
    k.0[0] = 0;
    k
}

/// Whether `a` and `b` are the same Gaussian bit for bit (mean and covariance, whatever the
/// weights): exactly when their [`shape_key`]s are equal.
///
/// Word by word, the likeliest difference (the mean) first: comparing two keys whole is a
/// `memcmp` call, which perf showed costing more than the rest of
/// [`sum_identical_maps`](crate::gm::sum_identical_maps).
#[inline]
pub(crate) fn same_shape(a: &Component, b: &Component) -> bool {
    let eq = |x: f64, y: f64| x.to_bits() == y.to_bits();
    eq(a.mean.x, b.mean.x)
        && eq(a.mean.y, b.mean.y)
        && eq(a.cov[(0, 0)], b.cov[(0, 0)])
        && eq(a.cov[(1, 0)], b.cov[(1, 0)])
        && eq(a.cov[(0, 1)], b.cov[(0, 1)])
        && eq(a.cov[(1, 1)], b.cov[(1, 1)])
}

/// A multiply-rotate hasher for [`ComponentKey`]s (the bits of floating-point values, already
/// well mixed in the mantissa): much cheaper than SipHash, and the tables are private to one
/// computation, so collision attacks are not a concern. Lookups only: nothing iterates the
/// tables, so their order never reaches the math.
#[derive(Default)]
pub(crate) struct WordHasher(u64);

impl Hasher for WordHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

/// A lookup table keyed by component bits.
pub(crate) type KeyMap<V> = HashMap<ComponentKey, V, BuildHasherDefault<WordHasher>>;

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    /// Equal exactly when every bit of every field is: each of the seven words alone makes two
    /// keys differ, and `-0.0` differs from `0.0`.
    #[test]
    fn keys_are_equal_exactly_when_the_bits_are() {
        let c = Component::new(0.5, Vector2::new(1.0, -2.0), Matrix2::new(3.0, 0.25, 0.25, 4.0));
        assert!(key(&c) == key(&c.clone()));
        for w in 0..7 {
            let mut k = key(&c);
            k.0[w] ^= 1 << 17;
            assert!(k != key(&c), "word {w}");
        }
        let zero = Component { mean: Vector2::new(0.0, 1.0), ..c };
        let minus_zero = Component { mean: Vector2::new(-0.0, 1.0), ..c };
        assert!(key(&zero) != key(&minus_zero));
        assert!(shape_key(&c) == shape_key(&Component { weight: 0.9, ..c }));
    }

    /// `same_shape` is the equality of `shape_key`s: the weight does not count, each of the six
    /// other words does, and `-0.0` differs from `0.0`.
    #[test]
    fn same_shape_is_the_equality_of_shape_keys() {
        let c = Component::new(0.5, Vector2::new(1.0, -2.0), Matrix2::new(3.0, 0.25, 0.25, 4.0));
        let others = [
            Component { weight: 0.9, ..c },
            Component { mean: Vector2::new(1.0 + 1e-12, -2.0), ..c },
            Component { mean: Vector2::new(1.0, -2.0 - 1e-12), ..c },
            Component { cov: Matrix2::new(3.5, 0.25, 0.25, 4.0), ..c },
            Component { cov: Matrix2::new(3.0, 0.5, 0.25, 4.0), ..c },
            Component { cov: Matrix2::new(3.0, 0.25, 0.5, 4.0), ..c },
            Component { cov: Matrix2::new(3.0, 0.25, 0.25, 4.5), ..c },
            Component { mean: Vector2::new(0.0, 1.0), ..c },
        ];
        for o in &others {
            assert_eq!(same_shape(&c, o), shape_key(&c) == shape_key(o), "{o:?}");
        }
        assert!(same_shape(&c, &others[0]));
        let minus_zero = Component { mean: Vector2::new(-0.0, 1.0), ..c };
        assert!(!same_shape(&others[7], &minus_zero));
    }
}
