//! [`Recycled`]: single-threaded shared ownership whose memory is reused
//! instead of freed, so that the iceoryx2 ports of [`crate::ipc::Service`]
//! allocate nothing per request once warm.
//!
//! Why by hand: iceoryx2 0.10 keeps the state of every loaned request and
//! response behind its service's `ArcThreadSafetyPolicy`, which for
//! `ipc::Service` is an `Rc` (upstream issue eclipse-iceoryx/iceoryx2#101:
//! one heap allocation per loan). No crate offers a recycling `Rc`, and the
//! policy trait needs only `new`, `clone` and `lock`.
//!
//! Freed blocks go to a free list of this thread, one list per memory
//! layout, linked through the blocks themselves; a new value takes a block
//! of its layout from there before it asks the allocator. The lists need no
//! memory of their own, so that after the first requests a loop's loans and
//! returns allocate nothing. Blocks still listed when the thread ends are
//! freed then.

use core::alloc::Layout;
use core::cell::{Cell, RefCell};
use core::fmt;
use core::ops::Deref;
use core::ptr::NonNull;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};

/// Distinct block layouts a thread keeps free lists for; blocks of further
/// layouts are freed as usual. iceoryx2's ports of one service use a
/// handful.
pub const LAYOUTS: usize = 16;

struct Inner<T> {
    owners: Cell<usize>,
    value: T,
}

/// A value shared by clones on one thread (like `Rc`); its block goes back
/// to this thread's free list when the last clone drops.
pub struct Recycled<T> {
    // NonNull: neither Send nor Sync, as the free list is per thread.
    inner: NonNull<Inner<T>>,
}

impl<T> Recycled<T> {
    /// Shares `value`; `None` when no block is free and the allocator
    /// has none.
    pub fn new(value: T) -> Option<Self> {
        let layout = Layout::new::<Inner<T>>();
        let block = FreeLists::take(layout).or_else(|| {
            // SAFETY: Inner holds a usize, so the layout is not zero-sized.
            NonNull::new(unsafe { std::alloc::alloc(layout) })
        })?;
        let inner = block.cast::<Inner<T>>();
        // SAFETY: the block is unused and has Inner<T>'s layout.
        unsafe {
            inner.as_ptr().write(Inner {
                owners: Cell::new(1),
                value,
            })
        };
        Some(Self { inner })
    }

    fn inner(&self) -> &Inner<T> {
        // SAFETY: the block lives while any clone does.
        unsafe { self.inner.as_ref() }
    }
}

impl<T> Deref for Recycled<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.inner().value
    }
}

impl<T> Clone for Recycled<T> {
    fn clone(&self) -> Self {
        let owners = &self.inner().owners;
        owners.set(owners.get() + 1);
        Self { inner: self.inner }
    }
}

impl<T> Drop for Recycled<T> {
    fn drop(&mut self) {
        let owners = &self.inner().owners;
        owners.set(owners.get() - 1);
        if owners.get() == 0 {
            // SAFETY: this was the last owner; the value is dropped once and
            // the block is not read again before it is reused.
            unsafe {
                core::ptr::drop_in_place(&mut (*self.inner.as_ptr()).value);
                FreeLists::give(self.inner.cast(), Layout::new::<Inner<T>>());
            }
        }
    }
}

impl<T: fmt::Debug> fmt::Debug for Recycled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("Recycled").field(&**self).finish()
    }
}

impl<T: Abandonable> Abandonable for Recycled<T> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // As iceoryx2's own single-threaded policy does: the last owner
        // abandons the value (and its block), any other drops its share.
        let this = this.as_ptr();
        let inner = unsafe { (*this).inner };
        if unsafe { inner.as_ref() }.owners.get() == 1 {
            unsafe { T::abandon_in_place(NonNull::from_mut(&mut (*inner.as_ptr()).value)) };
        } else {
            unsafe { core::ptr::drop_in_place(this) };
        }
    }
}

/// What [`Recycled::lock`](ArcSyncPolicy::lock) hands out: a plain borrow,
/// as one thread holds every clone.
pub struct Guard<'parent, T>(&'parent T);

impl<T> Deref for Guard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.0
    }
}

impl<'parent, T: Send + Abandonable> LockGuard<'parent, T> for Guard<'parent, T> {}

impl<T: Send + fmt::Debug + Abandonable> ArcSyncPolicy<T> for Recycled<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Recycled::new(value).ok_or(ArcSyncPolicyCreationError::InsufficientResources)
    }

    fn lock(&self) -> Guard<'_, T> {
        Guard(self)
    }
}

/// This thread's free blocks: per layout, the head of a list whose every
/// block starts with the pointer to the next.
struct FreeLists(RefCell<heapless::Vec<(Layout, Option<NonNull<u8>>), LAYOUTS>>);

std::thread_local! {
    static FREE: FreeLists = const { FreeLists(RefCell::new(heapless::Vec::new())) };
}

impl FreeLists {
    /// A free block of `layout`, if this thread has one.
    fn take(layout: Layout) -> Option<NonNull<u8>> {
        FREE.try_with(|f| {
            let mut lists = f.0.borrow_mut();
            let (_, head) = lists.iter_mut().find(|(l, _)| *l == layout)?;
            let block = (*head)?;
            // SAFETY: a listed block is unused and begins with the next link.
            *head = unsafe { block.cast::<Option<NonNull<u8>>>().as_ptr().read() };
            Some(block)
        })
        .ok()
        .flatten()
    }

    /// Lists `block` (unused, of `layout`) for reuse, or frees it when this
    /// thread keeps no list for its layout and has no room for one more,
    /// or is ending.
    ///
    /// # Safety
    /// `block` was allocated with `layout` and is not used again.
    unsafe fn give(block: NonNull<u8>, layout: Layout) {
        let listed = FREE.try_with(|f| {
            let mut lists = f.0.borrow_mut();
            let pos = match lists.iter().position(|(l, _)| *l == layout) {
                Some(p) => p,
                None => {
                    lists.push((layout, None)).ok()?;
                    lists.len() - 1
                }
            };
            let head = &mut lists[pos].1;
            // SAFETY: a block of a layout that holds a usize holds a pointer.
            unsafe { block.cast::<Option<NonNull<u8>>>().as_ptr().write(*head) };
            *head = Some(block);
            Some(())
        });
        if !matches!(listed, Ok(Some(()))) {
            // SAFETY: the caller's promise.
            unsafe { std::alloc::dealloc(block.as_ptr(), layout) };
        }
    }
}

impl Drop for FreeLists {
    fn drop(&mut self) {
        for (layout, mut head) in self.0.get_mut().drain(..) {
            while let Some(block) = head {
                // SAFETY: listed blocks are unused and begin with the next link.
                unsafe {
                    head = block.cast::<Option<NonNull<u8>>>().as_ptr().read();
                    std::alloc::dealloc(block.as_ptr(), layout);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    #[test]
    fn the_value_drops_once_with_its_last_clone_and_its_block_is_reused() {
        let drops = Rc::new(Cell::new(0));
        struct Counted(Rc<Cell<u32>>, [u64; 3]);
        impl Drop for Counted {
            fn drop(&mut self) {
                self.0.set(self.0.get() + 1);
            }
        }
        let a = Recycled::new(Counted(drops.clone(), [1, 2, 3])).unwrap();
        let b = a.clone();
        let first = a.inner.cast::<u8>();
        drop(a);
        assert_eq!(drops.get(), 0);
        assert_eq!(b.1, [1, 2, 3]);
        drop(b);
        assert_eq!(drops.get(), 1);
        // The same layout takes the freed block; the value is the new one.
        let c = Recycled::new(Counted(drops.clone(), [4, 5, 6])).unwrap();
        assert_eq!(c.inner.cast::<u8>(), first);
        assert_eq!(c.1, [4, 5, 6]);
        // Another layout gets another block while one is still listed.
        let d = Recycled::new([7u8; 40]).unwrap();
        assert_ne!(d.inner.cast::<u8>(), first);
        drop(c);
        assert_eq!(drops.get(), 2);
    }

    #[test]
    fn values_held_at_once_get_blocks_of_their_own() {
        let held: std::vec::Vec<Recycled<u64>> =
            (0..100).map(|k| Recycled::new(k).unwrap()).collect();
        for (k, v) in held.iter().enumerate() {
            assert_eq!(**v, k as u64);
        }
        let mut blocks: std::vec::Vec<_> = held.iter().map(|v| v.inner.cast::<u8>()).collect();
        blocks.sort();
        blocks.dedup();
        assert_eq!(blocks.len(), 100);
    }
}
