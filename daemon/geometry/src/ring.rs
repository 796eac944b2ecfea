//! A fixed-capacity ring of the newest values: what the engine keeps of each track's past and of
//! where it has driven. Pushing never allocates.

/// The newest `N` values pushed, oldest overwritten first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ring<T, const N: usize> {
    values: [T; N],
    /// Index of the newest value.
    head: usize,
    len: usize,
}

impl<T: Copy + Default, const N: usize> Default for Ring<T, N> {
    fn default() -> Self {
        Self {
            values: [T::default(); N],
            head: N - 1,
            len: 0,
        }
    }
}

impl<T, const N: usize> Ring<T, N> {
    pub fn push(&mut self, value: T) {
        self.head = (self.head + 1) % N;
        self.values[self.head] = value;
        self.len = (self.len + 1).min(N);
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The value `k` pushes before the newest (`k = 0`: newest).
    pub fn back(&self, k: usize) -> Option<&T> {
        (k < self.len).then(|| &self.values[(self.head + N - k) % N])
    }

    /// Newest first.
    pub fn iter_back(&self) -> impl Iterator<Item = &T> + '_ {
        (0..self.len).filter_map(move |k| self.back(k))
    }
}
