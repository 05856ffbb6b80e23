//! The operator impls `X8` and `X16` share, one macro over their intrinsics: each type's own
//! module invokes it where its intrinsics and its safety argument are.

/// `Default`, `Debug`, the arithmetic and mask operators of a one-register lane type
/// `$t($reg)`, from its intrinsics. The expansion's `unsafe` blocks rely on what the
/// invoking module guarantees: that its type's operations run only on CPUs with the
/// features the intrinsics need.
macro_rules! vector_ops {
    ($t:ident: add $add:ident, sub $sub:ident, mul $mul:ident, div $div:ident, and $and:ident,
     xor $xor:ident, splat $set1:ident, ones $ones:expr) => {
        impl Default for $t {
            #[inline(always)]
            fn default() -> $t {
                <$t as $crate::simd::Simd>::ZERO
            }
        }

        impl std::fmt::Debug for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                $crate::simd::Simd::to_array(*self).fmt(f)
            }
        }

        vector_ops!(@bin $t, Add add AddAssign add_assign $add);
        vector_ops!(@bin $t, Sub sub SubAssign sub_assign $sub);
        vector_ops!(@bin $t, Mul mul MulAssign mul_assign $mul);
        vector_ops!(@bin $t, Div div DivAssign div_assign $div);
        vector_ops!(@bin $t, BitAnd bitand BitAndAssign bitand_assign $and);

        impl std::ops::Neg for $t {
            type Output = $t;
            #[inline(always)]
            fn neg(self) -> $t {
                // SAFETY: see the invoking module (this type runs only where its features are).
                $t(unsafe { $xor(self.0, $set1(-0.0)) })
            }
        }

        impl std::ops::Not for $t {
            type Output = $t;
            #[inline(always)]
            fn not(self) -> $t {
                // SAFETY: see the invoking module (this type runs only where its features are).
                $t(unsafe { $xor(self.0, $ones) })
            }
        }
    };
    (@bin $t:ident, $tr:ident $f:ident $atr:ident $af:ident $intr:ident) => {
        impl std::ops::$tr for $t {
            type Output = $t;
            #[inline(always)]
            fn $f(self, o: $t) -> $t {
                // SAFETY: see the invoking module (this type runs only where its features are).
                $t(unsafe { $intr(self.0, o.0) })
            }
        }
        impl std::ops::$atr for $t {
            #[inline(always)]
            fn $af(&mut self, o: $t) {
                // SAFETY: see the invoking module (this type runs only where its features are).
                *self = $t(unsafe { $intr(self.0, o.0) });
            }
        }
    };
}
pub(crate) use vector_ops;
