//! Named parameters in one flat buffer, registered through a prefixing builder (candle-nn's
//! `VarMap` and `VarBuilder`, minus the tensors).
//!
//! A network's parameters live in one contiguous `Vec<f32>` ([`ParamStore`]), so the optimiser,
//! the Polyak average, the finite check and the gradient buffer each work on one slice. Layers
//! keep [`Slot`]s, not data: a layer's forward takes the store's slice, which is what lets a
//! target network share its online network's layers.
//!
//! Names and layouts are PyTorch's: a linear layer registers `weight` as `[out, in]` row-major and
//! `bias` as `[out]`, so a checkpoint's tensors load into `torch.nn` modules by name.

use crate::rng::Rng;

/// Where one tensor lives in a [`ParamStore`]'s buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    /// Index of the first element.
    pub offset: usize,
    /// Number of elements.
    pub len: usize,
}

impl Slot {
    /// The tensor's elements in `data` (a store's buffer or one laid out like it).
    pub fn of<'a>(&self, data: &'a [f32]) -> &'a [f32] {
        &data[self.offset..self.offset + self.len]
    }

    /// The tensor's elements in `data`, mutably.
    pub fn of_mut<'a>(&self, data: &'a mut [f32]) -> &'a mut [f32] {
        &mut data[self.offset..self.offset + self.len]
    }
}

/// One named tensor of a store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamInfo {
    /// Full dotted name, PyTorch style (`actor.lstm.weight_ih_l0`).
    pub name: String,
    /// Shape, PyTorch style (`[out, in]` for a weight).
    pub shape: Vec<usize>,
    /// Where its elements are.
    pub slot: Slot,
}

/// A set of named tensors in one contiguous buffer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ParamStore {
    data: Vec<f32>,
    infos: Vec<ParamInfo>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// A builder registering names under `prefix`, drawing initial values from `rng`.
    pub fn builder<'a>(&'a mut self, prefix: &str, rng: &'a mut Rng) -> VarBuilder<'a> {
        VarBuilder {
            store: self,
            rng,
            prefix: prefix.to_owned(),
        }
    }

    /// All elements.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// All elements, mutably.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// The tensors, in registration order.
    pub fn infos(&self) -> &[ParamInfo] {
        &self.infos
    }

    /// Total number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the store holds no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The tensor called `name`, if any.
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.infos
            .iter()
            .find(|i| i.name == name)
            .map(|i| i.slot.of(&self.data))
    }

    /// The same tensors and values with every name's leading `from` replaced by `to`
    /// (`critic1.` → `critic1_target.` makes a target network's store).
    pub fn renamed(&self, from: &str, to: &str) -> Self {
        let infos = self
            .infos
            .iter()
            .map(|i| ParamInfo {
                name: match i.name.strip_prefix(from) {
                    Some(rest) => format!("{to}{rest}"),
                    None => i.name.clone(),
                },
                ..i.clone()
            })
            .collect();
        Self {
            data: self.data.clone(),
            infos,
        }
    }

    /// This store followed by `other`'s tensors (their offsets shifted past this store's): one
    /// buffer for several networks, each of which keeps addressing its own part from zero.
    pub fn concat(mut self, other: &ParamStore) -> Self {
        let base = self.data.len();
        self.data.extend_from_slice(&other.data);
        self.infos.extend(other.infos.iter().map(|i| ParamInfo {
            slot: Slot {
                offset: i.slot.offset + base,
                len: i.slot.len,
            },
            ..i.clone()
        }));
        self
    }

    /// The first tensor holding a non-finite value, if any.
    pub fn first_non_finite(&self) -> Option<&str> {
        if crate::simd::all_finite(&self.data) {
            return None;
        }
        self.infos
            .iter()
            .find(|i| !crate::simd::all_finite(i.slot.of(&self.data)))
            .map(|i| i.name.as_str())
    }
}

/// Registers tensors in a [`ParamStore`] under a dotted prefix.
pub struct VarBuilder<'a> {
    store: &'a mut ParamStore,
    rng: &'a mut Rng,
    prefix: String,
}

impl VarBuilder<'_> {
    /// A builder for the sub-module `name` (`vb.pp("lstm")` registers `prefix.lstm.*`).
    pub fn pp(&mut self, name: &str) -> VarBuilder<'_> {
        VarBuilder {
            prefix: self.full_name(name),
            store: self.store,
            rng: self.rng,
        }
    }

    fn full_name(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_owned()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// Registers `name` with `shape`, drawn uniformly from (-bound, bound) (PyTorch's default
    /// initialisation of linear and LSTM layers, with bound 1/√fan_in).
    ///
    /// # Panics
    /// If the name is already taken.
    pub fn uniform(&mut self, name: &str, shape: &[usize], bound: f32) -> Slot {
        let full = self.full_name(name);
        assert!(
            self.store.get(&full).is_none(),
            "parameter {full} registered twice"
        );
        let len = shape.iter().product();
        let slot = Slot {
            offset: self.store.data.len(),
            len,
        };
        let bound = f64::from(bound);
        for _ in 0..len {
            let v = self.rng.uniform_in(-bound, bound) as f32;
            self.store.data.push(v);
        }
        self.store.infos.push(ParamInfo {
            name: full,
            shape: shape.to_vec(),
            slot,
        });
        slot
    }
}
