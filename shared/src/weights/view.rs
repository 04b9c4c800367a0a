//! The weights files read in place, without an allocator: what a bare-metal
//! program that embeds a bundle decodes them with.
//!
//! postcard's wire format (its specification, stable since 1.0) puts a
//! struct's fields in order, a sequence as a varint length and its
//! elements, an `f32` as 4 little-endian bytes and an `i8` as one byte. So
//! every vector of these files is a contiguous run of bytes that a view can
//! borrow: the int8 weights as they are, the f32 values as [`F32s`] over
//! their (unaligned) bytes. The lengths are varints, read with postcard
//! itself; the tests check these views against serde's decoding.

use crate::manifest::{MAX_ENSEMBLE, MAX_LINEAR};
use heapless::Vec;

/// f32 values, either in memory or as the little-endian bytes of a file
/// (which may not be aligned for `f32`, so they are read one at a time).
#[derive(Debug, Clone, Copy)]
pub enum F32s<'a> {
    /// Values in memory.
    Values(&'a [f32]),
    /// `4 * len` little-endian bytes.
    LeBytes(&'a [u8]),
}

impl<'a> F32s<'a> {
    /// How many values.
    pub fn len(&self) -> usize {
        match self {
            Self::Values(v) => v.len(),
            Self::LeBytes(b) => b.len() / 4,
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Value `i`, if there is one.
    pub fn get(&self, i: usize) -> Option<f32> {
        match self {
            Self::Values(v) => v.get(i).copied(),
            Self::LeBytes(b) => {
                let bytes = b.get(4 * i..4 * i + 4)?;
                Some(f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]))
            }
        }
    }

    /// The values `range`, if they are all there.
    pub fn slice(&self, range: core::ops::Range<usize>) -> Option<Self> {
        match self {
            Self::Values(v) => v.get(range).map(Self::Values),
            Self::LeBytes(b) => b.get(4 * range.start..4 * range.end).map(Self::LeBytes),
        }
    }

    /// Every value, first to last.
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        let (values, bytes): (&'a [f32], &'a [u8]) = match *self {
            Self::Values(v) => (v, &[]),
            Self::LeBytes(b) => (&[], b),
        };
        let decoded = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]));
        values.iter().copied().chain(decoded)
    }

    /// Copies the values into `out`, which must have their length.
    pub fn copy_to(&self, out: &mut [f32]) -> Result<(), ViewError> {
        if out.len() != self.len() {
            return Err(ViewError::Length);
        }
        for (o, v) in out.iter_mut().zip(self.iter()) {
            *o = v;
        }
        Ok(())
    }
}

/// Why the bytes are not a weights file this view can hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewError {
    /// The bytes end inside a value, or a length is not a varint.
    Truncated,
    /// Bytes follow the last value.
    TrailingBytes,
    /// More critic members or layers than the manifest's capacities
    /// ([`MAX_ENSEMBLE`], [`MAX_LINEAR`]).
    Capacity,
    /// A destination does not have the values' length.
    Length,
}

impl core::fmt::Display for ViewError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Truncated => write!(f, "weights file ends inside a value"),
            Self::TrailingBytes => write!(f, "weights file has bytes after its last value"),
            Self::Capacity => write!(
                f,
                "weights file has more than {MAX_ENSEMBLE} critic members or {MAX_LINEAR} layers"
            ),
            Self::Length => write!(f, "a destination does not have the values' length"),
        }
    }
}

impl core::error::Error for ViewError {}

/// A native weights file ([`super::NativeWeights`] when owned).
#[derive(Debug, Clone)]
pub struct NativeWeightsView<'a> {
    /// Proposer parameters.
    pub proposer: F32s<'a>,
    /// One parameter vector per critic member.
    pub critics: Vec<F32s<'a>, MAX_ENSEMBLE>,
}

/// One layer of an int8 weights file ([`super::Int8Layer`] when owned).
#[derive(Debug, Clone, Copy)]
pub struct Int8LayerView<'a> {
    /// `[in][out]` row-major, values in `-127..=127`.
    pub weight: &'a [i8],
    /// Per output channel.
    pub scale: F32s<'a>,
    /// Per input channel; empty for the first layer.
    pub smooth: F32s<'a>,
}

/// One network's layers in an int8 weights file.
pub type Int8NetView<'a> = Vec<Int8LayerView<'a>, MAX_LINEAR>;

/// An int8 weights file ([`super::Int8Weights`] when owned).
#[derive(Debug, Clone)]
pub struct Int8WeightsView<'a> {
    /// Proposer layers, first to last.
    pub proposer: Int8NetView<'a>,
    /// Layers of each critic member.
    pub critics: Vec<Int8NetView<'a>, MAX_ENSEMBLE>,
}

impl<'a> NativeWeightsView<'a> {
    /// Reads a native weights file.
    pub fn decode(bytes: &'a [u8]) -> Result<Self, ViewError> {
        let mut r = Reader(bytes);
        let proposer = r.f32s()?;
        let mut critics = Vec::new();
        for _ in 0..r.len()? {
            critics.push(r.f32s()?).map_err(|_| ViewError::Capacity)?;
        }
        r.finish()?;
        Ok(Self { proposer, critics })
    }
}

impl<'a> Int8WeightsView<'a> {
    /// Reads an int8 weights file.
    pub fn decode(bytes: &'a [u8]) -> Result<Self, ViewError> {
        let mut r = Reader(bytes);
        let proposer = r.net()?;
        let mut critics = Vec::new();
        for _ in 0..r.len()? {
            critics.push(r.net()?).map_err(|_| ViewError::Capacity)?;
        }
        r.finish()?;
        Ok(Self { proposer, critics })
    }
}

/// The bytes not read yet.
struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn len(&mut self) -> Result<usize, ViewError> {
        let (n, rest) =
            postcard::take_from_bytes::<usize>(self.0).map_err(|_| ViewError::Truncated)?;
        self.0 = rest;
        Ok(n)
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], ViewError> {
        if n > self.0.len() {
            return Err(ViewError::Truncated);
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }

    fn f32s(&mut self) -> Result<F32s<'a>, ViewError> {
        let n = self.len()?;
        Ok(F32s::LeBytes(
            self.take(n.checked_mul(4).ok_or(ViewError::Truncated)?)?,
        ))
    }

    fn net(&mut self) -> Result<Int8NetView<'a>, ViewError> {
        let mut layers = Vec::new();
        for _ in 0..self.len()? {
            let n = self.len()?;
            let layer = Int8LayerView {
                weight: bytemuck::cast_slice(self.take(n)?),
                scale: self.f32s()?,
                smooth: self.f32s()?,
            };
            layers.push(layer).map_err(|_| ViewError::Capacity)?;
        }
        Ok(layers)
    }

    fn finish(self) -> Result<(), ViewError> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(ViewError::TrailingBytes)
        }
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::super::{Int8Layer, Int8Weights, NativeWeights};
    use super::*;
    use std::vec;
    use std::vec::Vec as StdVec;

    fn values(f: F32s<'_>) -> StdVec<f32> {
        f.iter().collect()
    }

    fn layer(input: usize, output: usize, first: bool, salt: i32) -> Int8Layer {
        Int8Layer {
            weight: (0..input * output)
                .map(|i| ((i as i32 * 37 + salt) % 255 - 127) as i8)
                .collect(),
            scale: (0..output).map(|o| 0.01 + o as f32 * 1e-3).collect(),
            smooth: if first {
                vec![]
            } else {
                (0..input).map(|i| 0.5 + i as f32 / 7.0).collect()
            },
        }
    }

    fn int8_file() -> (Int8Weights, StdVec<u8>) {
        let w = Int8Weights {
            proposer: vec![layer(7, 300, true, 1), layer(300, 2, false, 2)],
            critics: vec![
                vec![layer(6, 5, true, 3), layer(5, 1, false, 4)],
                vec![layer(6, 5, true, 5), layer(5, 1, false, 6)],
            ],
        };
        let bytes = postcard::to_allocvec(&w).unwrap();
        (w, bytes)
    }

    #[test]
    fn the_views_read_what_serde_wrote() {
        let native = NativeWeights {
            proposer: (0..1000).map(|i| (i as f32).sin() * 3.0).collect(),
            critics: vec![vec![f32::MIN_POSITIVE, -0.0, 1e30], vec![]],
        };
        let bytes = postcard::to_allocvec(&native).unwrap();
        let v = NativeWeightsView::decode(&bytes).unwrap();
        assert_eq!(values(v.proposer), native.proposer);
        let critics: StdVec<_> = v.critics.iter().map(|c| values(*c)).collect();
        assert_eq!(critics, native.critics);

        let (w, bytes) = int8_file();
        let v = Int8WeightsView::decode(&bytes).unwrap();
        let owned = |net: &Int8NetView<'_>| -> StdVec<Int8Layer> {
            net.iter()
                .map(|l| Int8Layer {
                    weight: l.weight.to_vec(),
                    scale: values(l.scale),
                    smooth: values(l.smooth),
                })
                .collect()
        };
        assert_eq!(owned(&v.proposer), w.proposer);
        let critics: StdVec<_> = v.critics.iter().map(owned).collect();
        assert_eq!(critics, w.critics);
    }

    #[test]
    fn truncated_or_padded_files_are_refused() {
        let (_, bytes) = int8_file();
        for cut in [0, 1, 2, bytes.len() / 2, bytes.len() - 1] {
            assert_eq!(
                Int8WeightsView::decode(&bytes[..cut]).err(),
                Some(ViewError::Truncated),
                "{cut}"
            );
        }
        let mut padded = bytes.clone();
        padded.push(0);
        assert_eq!(
            Int8WeightsView::decode(&padded).err(),
            Some(ViewError::TrailingBytes)
        );
        // A length beyond the file is refused, not allocated.
        assert_eq!(
            NativeWeightsView::decode(&[0xff, 0xff, 0xff, 0xff, 0x0f]).err(),
            Some(ViewError::Truncated)
        );
    }

    #[test]
    fn more_members_than_the_manifest_holds_are_refused() {
        let native = NativeWeights {
            proposer: vec![1.0],
            critics: vec![vec![]; MAX_ENSEMBLE + 1],
        };
        let bytes = postcard::to_allocvec(&native).unwrap();
        assert_eq!(
            NativeWeightsView::decode(&bytes).err(),
            Some(ViewError::Capacity)
        );
    }

    #[test]
    fn f32s_in_memory_and_as_bytes_agree() {
        let v = [1.5f32, -2.25, 1e-20];
        let b: StdVec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        let (a, c) = (F32s::Values(&v), F32s::LeBytes(&b));
        assert_eq!(values(a), values(c));
        assert_eq!(
            values(a.slice(1..3).unwrap()),
            values(c.slice(1..3).unwrap())
        );
        assert!(a.slice(2..4).is_none() && c.slice(2..4).is_none());
        let mut out = [0f32; 3];
        c.copy_to(&mut out).unwrap();
        assert_eq!(out, v);
        assert_eq!(c.copy_to(&mut [0f32; 2]), Err(ViewError::Length));
    }
}
