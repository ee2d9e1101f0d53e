//! The transcendental kernels as inline Cranelift IR: an operation-for-operation translation of
//! the `libm` crate's `sin`, `cos`, `exp`, `log` and `tanh` (with its `expm1`), the functions the
//! interpreter calls through [`crate::gp::ops::LibmFn`]. Same constants, same float operations in
//! the same order, same integer tricks on the bit patterns, so every result is the same double.
//!
//! The crate's branches are real where it pays: the common path of each kernel runs straight,
//! and the rare inputs of sin/cos (`|x| >= 2^20 * pi/2`, inf, NaN: its `rem_pio2_large`), exp
//! (`|x| >= 708.39`, NaN) and log (anything but a positive normal finite `x`) go to a cold block
//! that calls the crate's own function out of line. Smaller branches inside a path become
//! selects: every variant is computed and the one the original takes is chosen, which is exact
//! because each variant's operations are unchanged. Two identities of IEEE round-to-nearest
//! arithmetic are used to share work and are stated where used (`a + b == a - (-b)`,
//! `(-a) / b == -(a / b)`); divisions of paths that exclude each other share one `fdiv` with
//! selected operands.
//!
//! This module must never emit `fma`, `fmin`/`fmax`, or any float operation that the crate's
//! code (built for x86_64 without FMA) does not perform.

// The constants are copied digit for digit from the crate (and its FreeBSD origin), so they can be
// compared with it; they are not approximations of std's constants.
#![allow(clippy::excessive_precision, clippy::approx_constant)]

use cranelift_codegen::ir::condcodes::{FloatCC, IntCC};
use cranelift_codegen::ir::{FuncRef, InstBuilder, MemFlagsData, Value, types};
use cranelift_frontend::FunctionBuilder;

use crate::gp::ops::LibmFn;

// k_sin's coefficients (libm/src/math/k_sin.rs).
const K_S1: f64 = -1.66666666666666324348e-01;
const K_S2: f64 = 8.33333333332248946124e-03;
const K_S3: f64 = -1.98412698298579493134e-04;
const K_S4: f64 = 2.75573137070700676789e-06;
const K_S5: f64 = -2.50507602534068634195e-08;
const K_S6: f64 = 1.58969099521155010221e-10;

/// Emits one kernel into the current block of a function under construction.
pub(crate) struct KernelEmitter<'a, 'b> {
    pub b: &'a mut FunctionBuilder<'b>,
}

impl KernelEmitter<'_, '_> {
    /// `f(x)` inline. `fallback` must be the out-of-line crate function for `sin`/`cos` (the
    /// huge-argument path); the other kernels need none.
    pub(crate) fn emit(&mut self, f: LibmFn, x: Value, fallback: Option<FuncRef>) -> Value {
        match f {
            LibmFn::Sin | LibmFn::Cos => {
                let fallback = fallback.expect("sin/cos need their out-of-line fallback");
                self.sin_cos(f == LibmFn::Sin, x, fallback)
            }
            LibmFn::Exp => self.exp(x, fallback.expect("exp needs its out-of-line fallback")),
            LibmFn::Log => self.log(x, fallback.expect("log needs its out-of-line fallback")),
            LibmFn::Tanh => self.tanh(x),
        }
    }

    // --- small helpers: one Cranelift instruction each -------------------------------------

    fn f(&mut self, c: f64) -> Value {
        self.b.ins().f64const(c)
    }
    fn i(&mut self, c: i64) -> Value {
        self.b.ins().iconst(types::I64, c)
    }
    fn add(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().fadd(a, b)
    }
    fn sub(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().fsub(a, b)
    }
    fn mul(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().fmul(a, b)
    }
    fn div(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().fdiv(a, b)
    }
    /// `c * a` with a constant first operand, as the crate writes it.
    fn kmul(&mut self, c: f64, a: Value) -> Value {
        let c = self.f(c);
        self.mul(c, a)
    }
    /// `c + a` with a constant first operand.
    fn kadd(&mut self, c: f64, a: Value) -> Value {
        let c = self.f(c);
        self.add(c, a)
    }
    /// `c - a` with a constant first operand.
    fn ksub(&mut self, c: f64, a: Value) -> Value {
        let c = self.f(c);
        self.sub(c, a)
    }
    /// `a - c`.
    fn subk(&mut self, a: Value, c: f64) -> Value {
        let c = self.f(c);
        self.sub(a, c)
    }
    /// `a + c`.
    fn addk(&mut self, a: Value, c: f64) -> Value {
        let c = self.f(c);
        self.add(a, c)
    }
    fn sel(&mut self, cond: Value, a: Value, b: Value) -> Value {
        self.b.ins().select(cond, a, b)
    }
    fn fsel(&mut self, cond: Value, a: f64, b: f64) -> Value {
        let a = self.f(a);
        let b = self.f(b);
        self.sel(cond, a, b)
    }
    fn isel(&mut self, cond: Value, a: i64, b: i64) -> Value {
        let a = self.i(a);
        let b = self.i(b);
        self.sel(cond, a, b)
    }
    fn bits(&mut self, x: Value) -> Value {
        self.b.ins().bitcast(types::I64, MemFlagsData::new(), x)
    }
    fn float_of(&mut self, i: Value) -> Value {
        self.b.ins().bitcast(types::F64, MemFlagsData::new(), i)
    }
    /// The high 32 bits of `x`'s pattern, as an `I64` in `0..2^32` (the crate's `u32` word).
    fn high_word(&mut self, bits: Value) -> Value {
        self.b.ins().ushr_imm_s(bits, 32)
    }
    fn icmp(&mut self, cc: IntCC, a: Value, k: i64) -> Value {
        self.b.ins().icmp_imm_s(cc, a, k)
    }
    fn fcmp(&mut self, cc: FloatCC, a: Value, k: f64) -> Value {
        let k = self.f(k);
        self.b.ins().fcmp(cc, a, k)
    }
    fn and(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().band(a, b)
    }
    fn or(&mut self, a: Value, b: Value) -> Value {
        self.b.ins().bor(a, b)
    }
    /// Rust's `f as i32` (saturating, NaN -> 0), widened to `I64`.
    fn trunc_i32(&mut self, x: Value) -> Value {
        let i = self.b.ins().fcvt_to_sint_sat(types::I32, x);
        self.b.ins().sextend(types::I64, i)
    }
    /// `k as f64` for an `I64` holding an `i32`.
    fn float_of_int(&mut self, k: Value) -> Value {
        self.b.ins().fcvt_from_sint(types::F64, k)
    }
    /// `f64::from_bits(((bias + k) as u64 & 0x7ff) << 52)`: `2^k` for the exponents used here.
    fn pow2(&mut self, bias: i64, k: Value, negate_k: bool) -> Value {
        let k = if negate_k { self.b.ins().ineg(k) } else { k };
        let e = self.b.ins().iadd_imm_s(k, bias);
        let e = self.b.ins().band_imm_s(e, 0x7ff);
        let e = self.b.ins().ishl_imm_s(e, 52);
        self.float_of(e)
    }

    // --- sin, cos (libm/src/math/{sin,cos,rem_pio2,k_sin,k_cos}.rs) ------------------------

    fn sin_cos(&mut self, is_sin: bool, x: Value, fallback: FuncRef) -> Value {
        let bits = self.bits(x);
        let hw = self.high_word(bits);
        let ix = self.b.ins().band_imm_s(hw, 0x7fff_ffff);
        // Three real branches, as the crate has them: |x| ~<= pi/4 needs no reduction (the
        // common case, kept short); rem_pio2's large path (|x| ~>= 2^20 pi/2, inf, NaN) is the
        // crate's own function, out of line; the rest is reduced inline.
        let le_pio4 = self.icmp(IntCC::UnsignedLessThanOrEqual, ix, 0x3fe9_21fb);
        let tiny = self.b.create_block();
        let rest = self.b.create_block();
        let join = self.b.create_block();
        let result = self.b.append_block_param(join, types::F64);
        self.b.ins().brif(le_pio4, tiny, &[], rest, &[]);
        self.b.seal_block(tiny);
        self.b.seal_block(rest);

        self.b.switch_to_block(tiny);
        let r = if is_sin {
            // |x| < 2^-26: x; else k_sin(x, 0.0, 0) = x + v*(S1 + z*r).
            let (z, _, sr) = self.k_sin_r(x);
            let v = self.mul(z, x);
            let zr = self.mul(z, sr);
            let s = self.kadd(K_S1, zr);
            let vs = self.mul(v, s);
            let ks0 = self.add(x, vs);
            let tiny_x = self.icmp(IntCC::UnsignedLessThan, ix, 0x3e50_0000);
            self.sel(tiny_x, x, ks0)
        } else {
            // |x| < 2^-27 sqrt(2): 1.0 (x as i32 == 0 always holds there); else k_cos(x, 0.0).
            let zero = self.f(0.0);
            let kc = self.k_cos(x, zero);
            let tiny_x = self.icmp(IntCC::UnsignedLessThan, ix, 0x3e46_a09e);
            let one = self.f(1.0);
            self.sel(tiny_x, one, kc)
        };
        self.b.ins().jump(join, &[r.into()]);

        self.b.switch_to_block(rest);
        let huge = self.icmp(IntCC::UnsignedGreaterThanOrEqual, ix, 0x4139_21fb);
        let r = self.or_fallback(huge, x, fallback, |e| {
            e.sin_cos_reduced(is_sin, x, bits, ix)
        });
        self.b.ins().jump(join, &[r.into()]);
        self.b.seal_block(join);
        self.b.switch_to_block(join);
        result
    }

    /// k_sin's `z = x*x`, `w = z*z` and `r = S2 + z*(S3 + z*S4) + z*w*(S5 + z*S6)`.
    fn k_sin_r(&mut self, x: Value) -> (Value, Value, Value) {
        let z = self.mul(x, x);
        let w = self.mul(z, z);
        let a = self.kmul_after(z, K_S4);
        let a = self.kadd(K_S3, a);
        let a = self.mul(z, a);
        let a = self.kadd(K_S2, a);
        let zw = self.mul(z, w);
        let b6 = self.kmul_after(z, K_S6);
        let b6 = self.kadd(K_S5, b6);
        let bb = self.mul(zw, b6);
        let r = self.add(a, bb);
        (z, w, r)
    }

    /// k_sin(x, y, 1) = x - ((z*(0.5*y - v*r) - y) - v*S1).
    fn k_sin1(&mut self, x: Value, y: Value) -> Value {
        let (z, _, sr) = self.k_sin_r(x);
        let v = self.mul(z, x);
        let hy = self.kmul(0.5, y);
        let vr = self.mul(v, sr);
        let q = self.sub(hy, vr);
        let q = self.mul(z, q);
        let q = self.sub(q, y);
        let vs1 = self.kmul_after(v, K_S1);
        let q = self.sub(q, vs1);
        self.sub(x, q)
    }

    /// k_cos(x, y): r = z*(C1 + z*(C2 + z*C3)) + w*w*(C4 + z*(C5 + z*C6)); hz = 0.5*z;
    /// w = 1 - hz; w + (((1 - w) - hz) + (z*r - x*y)).
    fn k_cos(&mut self, x: Value, y: Value) -> Value {
        const C1: f64 = 4.16666666666666019037e-02;
        const C2: f64 = -1.38888888888741095749e-03;
        const C3: f64 = 2.48015872894767294178e-05;
        const C4: f64 = -2.75573143513906633035e-07;
        const C5: f64 = 2.08757232129817482790e-09;
        const C6: f64 = -1.13596475577881948265e-11;
        let z = self.mul(x, x);
        let w = self.mul(z, z);
        let c = self.kmul_after(z, C3);
        let c = self.kadd(C2, c);
        let c = self.mul(z, c);
        let c = self.kadd(C1, c);
        let c = self.mul(z, c);
        let ww = self.mul(w, w);
        let e = self.kmul_after(z, C6);
        let e = self.kadd(C5, e);
        let e = self.mul(z, e);
        let e = self.kadd(C4, e);
        let e = self.mul(ww, e);
        let cr = self.add(c, e);
        let hz = self.kmul(0.5, z);
        let wc = self.ksub(1.0, hz);
        let t = self.ksub(1.0, wc);
        let t = self.sub(t, hz);
        let zr = self.mul(z, cr);
        let xy = self.mul(x, y);
        let u = self.sub(zr, xy);
        let t = self.add(t, u);
        self.add(wc, t)
    }

    /// sin/cos for `pi/4 < |x| < 2^20 pi/2`: rem_pio2's small and medium paths, then k_sin/k_cos.
    fn sin_cos_reduced(&mut self, is_sin: bool, x: Value, bits: Value, ix: Value) -> Value {
        const TO_INT: f64 = 1.5 / f64::EPSILON;
        const INV_PIO2: f64 = 6.36619772367581382433e-01;
        const PIO2_1: f64 = 1.57079632673412561417e+00;
        const PIO2_1T: f64 = 6.07710050650619224932e-11;
        const PIO2_2: f64 = 6.07710050630396597660e-11;
        const PIO2_2T: f64 = 2.02226624879595063154e-21;
        const PIO2_3: f64 = 2.02226624871116645580e-21;
        const PIO2_3T: f64 = 8.47842766036889956997e-32;

        let sign = self.icmp(IntCC::SignedLessThan, bits, 0);

        // Small path, |x| ~<= 9pi/4: x - k*PIO2_1 (k = 1..4). For x < 0 the crate adds
        // k*PIO2_1 where we subtract -(k*PIO2_1): the same IEEE operation.
        let le_3pio4 = self.icmp(IntCC::UnsignedLessThanOrEqual, ix, 0x4002_d97c);
        let le_5pio4 = self.icmp(IntCC::UnsignedLessThanOrEqual, ix, 0x400f_6a7a);
        let le_7pio4 = self.icmp(IntCC::UnsignedLessThanOrEqual, ix, 0x4015_fdbc);
        let pick = |e: &mut Self, v: [f64; 4]| {
            let c34 = e.fsel(le_7pio4, v[2], v[3]);
            let c2 = e.f(v[1]);
            let c234 = e.sel(le_5pio4, c2, c34);
            let c1 = e.f(v[0]);
            let c = e.sel(le_3pio4, c1, c234);
            e.b.ins().fcopysign(c, x)
        };
        let c1 = pick(self, [PIO2_1, 2.0 * PIO2_1, 3.0 * PIO2_1, 4.0 * PIO2_1]);
        let c2 = pick(self, [PIO2_1T, 2.0 * PIO2_1T, 3.0 * PIO2_1T, 4.0 * PIO2_1T]);
        let z = self.sub(x, c1);
        let s_y0 = self.sub(z, c2);
        let d = self.sub(z, s_y0);
        let s_y1 = self.sub(d, c2);
        let k34 = self.isel(le_7pio4, 3, 4);
        let k2 = self.i(2);
        let k234 = self.sel(le_5pio4, k2, k34);
        let k1 = self.i(1);
        let k = self.sel(le_3pio4, k1, k234);
        let neg_k = self.b.ins().ineg(k);
        let s_n = self.sel(sign, neg_k, k);

        // Medium path: up to three rounds of Cody-Waite reduction.
        let xi = self.kmul_after(x, INV_PIO2);
        let tmp = self.addk(xi, TO_INT);
        let f_n = self.subk(tmp, TO_INT);
        let m_n = self.trunc_i32(f_n);
        let p = self.kmul_after(f_n, PIO2_1);
        let r1 = self.sub(x, p);
        let w1 = self.kmul_after(f_n, PIO2_1T);
        let y01 = self.sub(r1, w1);
        let ex = self.b.ins().ushr_imm_s(ix, 20);
        let exp_of = |e: &mut Self, y: Value| {
            let b = e.bits(y);
            let b = e.b.ins().ushr_imm_s(b, 52);
            let b = e.b.ins().band_imm_s(b, 0x7ff);
            e.b.ins().isub(ex, b)
        };
        let gap1 = exp_of(self, y01);
        let round = |e: &mut Self, r: Value, hi: f64, lo: f64| {
            // t = r; w = fn*hi; r = t - w; w = fn*lo - ((t - r) - w); y0 = r - w
            let wa = e.kmul_after(f_n, hi);
            let rn = e.sub(r, wa);
            let wb = e.kmul_after(f_n, lo);
            let tr = e.sub(r, rn);
            let trw = e.sub(tr, wa);
            let w = e.sub(wb, trw);
            let y0 = e.sub(rn, w);
            (rn, w, y0)
        };
        let (r2, w2, y02) = round(self, r1, PIO2_2, PIO2_2T);
        let gap2 = exp_of(self, y02);
        let (r3, w3, y03) = round(self, r2, PIO2_3, PIO2_3T);
        let two = self.icmp(IntCC::SignedGreaterThan, gap1, 16);
        let three0 = self.icmp(IntCC::SignedGreaterThan, gap2, 49);
        let three = self.and(two, three0);
        let pick3 = |e: &mut Self, a: Value, b: Value, c: Value| {
            let bc = e.sel(three, c, b);
            e.sel(two, bc, a)
        };
        let m_r = pick3(self, r1, r2, r3);
        let m_w = pick3(self, w1, w2, w3);
        let m_y0 = pick3(self, y01, y02, y03);
        let d = self.sub(m_r, m_y0);
        let m_y1 = self.sub(d, m_w);

        // Which path rem_pio2 takes: the small one unless |x| ~= pi/2, pi, 3pi/2, 2pi
        // (cancellation) or |x| > 9pi/4.
        let low = self.b.ins().band_imm_s(ix, 0xfffff);
        let near = self.icmp(IntCC::Equal, low, 0x921fb);
        let c_a = self.and(le_5pio4, near);
        let c_b = self.icmp(IntCC::Equal, ix, 0x4012_d97c);
        let c_c = self.icmp(IntCC::Equal, ix, 0x4019_21fb);
        let c_ab = self.or(c_a, c_b);
        let cancel = self.or(c_ab, c_c);
        let le_9pio4 = self.icmp(IntCC::UnsignedLessThanOrEqual, ix, 0x401c_463b);
        let no_cancel = self.icmp(IntCC::Equal, cancel, 0);
        let small = self.and(le_9pio4, no_cancel);
        let y0 = self.sel(small, s_y0, m_y0);
        let y1 = self.sel(small, s_y1, m_y1);
        let n = self.sel(small, s_n, m_n);
        let ks = self.k_sin1(y0, y1);
        let kc = self.k_cos(y0, y1);

        // Quadrant n & 3.
        let odd = self.b.ins().band_imm_s(n, 1);
        let odd = self.icmp(IntCC::NotEqual, odd, 0);
        let (base, sign_bit_of) = if is_sin {
            // 0: S, 1: C, 2: -S, 3: -C
            (self.sel(odd, kc, ks), n)
        } else {
            // 0: C, 1: -S, 2: -C, 3: S
            let n1 = self.b.ins().iadd_imm_s(n, 1);
            (self.sel(odd, ks, kc), n1)
        };
        let neg = self.b.ins().band_imm_s(sign_bit_of, 2);
        let neg = self.icmp(IntCC::NotEqual, neg, 0);
        let negated = self.b.ins().fneg(base);
        self.sel(neg, negated, base)
    }

    /// `a * c` with a constant second operand.
    fn kmul_after(&mut self, a: Value, c: f64) -> Value {
        let c = self.f(c);
        self.mul(a, c)
    }

    /// `rare ? fallback(x) : hot()`: the rare inputs go to a cold block that calls the crate's
    /// own function out of line (so they are its bits by construction); `hot` emits the common
    /// path straight, in a block of its own. Returns the joined result.
    fn or_fallback(
        &mut self,
        rare: Value,
        x: Value,
        fallback: FuncRef,
        hot: impl FnOnce(&mut Self) -> Value,
    ) -> Value {
        let cold = self.b.create_block();
        let hot_block = self.b.create_block();
        let join = self.b.create_block();
        let result = self.b.append_block_param(join, types::F64);
        self.b.ins().brif(rare, cold, &[], hot_block, &[]);
        self.b.seal_block(cold);
        self.b.seal_block(hot_block);
        self.b.set_cold_block(cold);

        self.b.switch_to_block(cold);
        let call = self.b.ins().call(fallback, &[x]);
        let r = self.b.inst_results(call)[0];
        self.b.ins().jump(join, &[r.into()]);

        self.b.switch_to_block(hot_block);
        let r = hot(self);
        self.b.ins().jump(join, &[r.into()]);
        self.b.seal_block(join);
        self.b.switch_to_block(join);
        result
    }

    // --- exp (libm/src/math/exp.rs, with generic scalbn) ------------------------------------

    fn exp(&mut self, x: Value, fallback: FuncRef) -> Value {
        let bits = self.bits(x);
        let hw = self.high_word(bits);
        let hx = self.b.ins().band_imm_s(hw, 0x7fff_ffff);
        // |x| >= 708.39 (overflow, results that scalbn pre-scales or flushes, inf, NaN) is the
        // crate's special-case branch: out of line. Below it k is in -1022..=1022, so scalbn is
        // the single product y * 2^k.
        let rare = self.icmp(IntCC::UnsignedGreaterThanOrEqual, hx, 0x4086_232b);
        self.or_fallback(rare, x, fallback, |e| e.exp_hot(x, bits, hx))
    }

    /// exp for |x| < 708.39.
    fn exp_hot(&mut self, x: Value, bits: Value, hx: Value) -> Value {
        const LN2HI: f64 = 6.93147180369123816490e-01;
        const LN2LO: f64 = 1.90821492927058770002e-10;
        const INVLN2: f64 = 1.44269504088896338700e+00;
        const P1: f64 = 1.66666666666666019037e-01;
        const P2: f64 = -2.77777777770155933842e-03;
        const P3: f64 = 6.61375632143793436117e-05;
        const P4: f64 = -1.65339022054652515390e-06;
        const P5: f64 = 4.13813679705723846039e-08;

        let sign = self.icmp(IntCC::SignedLessThan, bits, 0);
        // k: |x| >= 1.5 ln2: (INVLN2*x + HALF[sign]) as i32; else 1 - 2*sign.
        let half = self.fsel(sign, -0.5, 0.5);
        let ix = self.kmul(INVLN2, x);
        let kx = self.add(ix, half);
        let k_far = self.trunc_i32(kx);
        let k_near = self.isel(sign, -1, 1);
        let far = self.icmp(IntCC::UnsignedGreaterThanOrEqual, hx, 0x3ff0_a2b2);
        let k_red = self.sel(far, k_far, k_near);
        let kf = self.float_of_int(k_red);
        // hi = x - k*LN2HI; lo = k*LN2LO; x = hi - lo (for |x| > 0.5 ln2, else hi = x, lo = 0)
        let p = self.kmul_after(kf, LN2HI);
        let hi_red = self.sub(x, p);
        let lo_red = self.kmul_after(kf, LN2LO);
        let x_red = self.sub(hi_red, lo_red);
        let reduce = self.icmp(IntCC::UnsignedGreaterThan, hx, 0x3fd6_2e42);
        let hi = self.sel(reduce, hi_red, x);
        let zero = self.f(0.0);
        let lo = self.sel(reduce, lo_red, zero);
        let xr = self.sel(reduce, x_red, x);
        let k0 = self.i(0);
        let k = self.sel(reduce, k_red, k0);

        // xx = x*x; c = x - xx*(P1 + xx*(P2 + xx*(P3 + xx*(P4 + xx*P5))))
        let xx = self.mul(xr, xr);
        let p = self.kmul_after(xx, P5);
        let p = self.kadd(P4, p);
        let p = self.mul(xx, p);
        let p = self.kadd(P3, p);
        let p = self.mul(xx, p);
        let p = self.kadd(P2, p);
        let p = self.mul(xx, p);
        let p = self.kadd(P1, p);
        let p = self.mul(xx, p);
        let c = self.sub(xr, p);
        // y = 1 + (x*c/(2 - c) - lo + hi)
        let xc = self.mul(xr, c);
        let den = self.ksub(2.0, c);
        let q = self.div(xc, den);
        let q = self.sub(q, lo);
        let q = self.add(q, hi);
        let y = self.kadd(1.0, q);
        // scalbn(y, k) for k in -1022..=1022 is y * 2^k; k == 0 gives y * 1.0 == y.
        let scale = self.pow2(1023, k, false);
        let main = self.mul(y, scale);
        // |x| <= 2^-28: 1 + x.
        let tiny = self.icmp(IntCC::UnsignedLessThanOrEqual, hx, 0x3e30_0000);
        let one_x = self.kadd(1.0, x);
        self.sel(tiny, one_x, main)
    }

    // --- log (libm/src/math/log.rs) ---------------------------------------------------------

    fn log(&mut self, x: Value, fallback: FuncRef) -> Value {
        let ui = self.bits(x);
        let hx = self.high_word(ui);
        // Positive normal finite x (0x00100000 <= hx < 0x7ff00000) is the crate's main path;
        // zero, negatives, subnormals, inf and NaN are out of line.
        let off = self.b.ins().iadd_imm_s(hx, -0x0010_0000);
        let rare = self.icmp(
            IntCC::UnsignedGreaterThanOrEqual,
            off,
            0x7ff0_0000 - 0x0010_0000,
        );
        self.or_fallback(rare, x, fallback, |e| e.log_hot(ui, hx))
    }

    /// log for positive normal finite x.
    fn log_hot(&mut self, ui: Value, hx: Value) -> Value {
        const LN2_HI: f64 = 6.93147180369123816490e-01;
        const LN2_LO: f64 = 1.90821492927058770002e-10;
        const LG1: f64 = 6.666666666666735130e-01;
        const LG2: f64 = 3.999999999940941908e-01;
        const LG3: f64 = 2.857142874366239149e-01;
        const LG4: f64 = 2.222219843214978396e-01;
        const LG5: f64 = 1.818357216161805012e-01;
        const LG6: f64 = 1.531383769920937332e-01;
        const LG7: f64 = 1.479819860511658591e-01;

        // hx += 0x3ff00000 - 0x3fe6a09e (no u32 wrap below 0x7ff00000); k = (hx >> 20) - 0x3ff;
        // hx = (hx & 0x000fffff) + 0x3fe6a09e; x = from_bits(hx << 32 | low word)
        let hx2 = self.b.ins().iadd_imm_s(hx, 0x3ff0_0000 - 0x3fe6_a09e);
        let e = self.b.ins().ushr_imm_s(hx2, 20);
        let k = self.b.ins().iadd_imm_s(e, -0x3ff);
        let m = self.b.ins().band_imm_s(hx2, 0x000f_ffff);
        let m = self.b.ins().iadd_imm_s(m, 0x3fe6_a09e);
        let m = self.b.ins().ishl_imm_s(m, 32);
        let lo = self.b.ins().band_imm_s(ui, 0xffff_ffff);
        let ui2 = self.or(m, lo);
        let xr = self.float_of(ui2);

        let f = self.subk(xr, 1.0);
        let hf = self.kmul(0.5, f);
        let hfsq = self.mul(hf, f);
        let two_f = self.kadd(2.0, f);
        let s = self.div(f, two_f);
        let z = self.mul(s, s);
        let w = self.mul(z, z);
        // t1 = w*(LG2 + w*(LG4 + w*LG6)); t2 = z*(LG1 + w*(LG3 + w*(LG5 + w*LG7)))
        let t1 = self.kmul_after(w, LG6);
        let t1 = self.kadd(LG4, t1);
        let t1 = self.mul(w, t1);
        let t1 = self.kadd(LG2, t1);
        let t1 = self.mul(w, t1);
        let t2 = self.kmul_after(w, LG7);
        let t2 = self.kadd(LG5, t2);
        let t2 = self.mul(w, t2);
        let t2 = self.kadd(LG3, t2);
        let t2 = self.mul(w, t2);
        let t2 = self.kadd(LG1, t2);
        let t2 = self.mul(z, t2);
        let r = self.add(t2, t1);
        let dk = self.float_of_int(k);
        // s*(hfsq + r) + dk*LN2_LO - hfsq + f + dk*LN2_HI
        let a = self.add(hfsq, r);
        let a = self.mul(s, a);
        let b = self.kmul_after(dk, LN2_LO);
        let a = self.add(a, b);
        let a = self.sub(a, hfsq);
        let a = self.add(a, f);
        let b = self.kmul_after(dk, LN2_HI);
        let main = self.add(a, b);
        // x == 1 returns +0 before the reduction.
        let is_one = self.icmp(IntCC::Equal, ui, 0x3ff0_0000_0000_0000);
        let zero = self.f(0.0);
        self.sel(is_one, zero, main)
    }

    // --- tanh (libm/src/math/tanh.rs) and expm1 (libm/src/math/expm1.rs) -------------------

    fn tanh(&mut self, x: Value) -> Value {
        let bits = self.bits(x);
        let sign = self.icmp(IntCC::SignedLessThan, bits, 0);
        let ax = self.b.ins().fabs(x); // clears the sign bit, as `ui &= !1 / 2`
        let ab = self.bits(ax);
        let w = self.high_word(ab);
        // Two real paths, as the crate's expm1 arguments split: |x| > log(5/3)/2 (expm1(2|x|),
        // k >= 1; with |x| > 20 and NaN folded in by selects), and below (expm1(-2|x|), k in
        // {0, -1}; subnormals selected). No call.
        let gt_b = self.icmp(IntCC::UnsignedGreaterThan, w, 0x3fd0_58ae);
        let high = self.b.create_block();
        let low = self.b.create_block();
        let join = self.b.create_block();
        let result = self.b.append_block_param(join, types::F64);
        self.b.ins().brif(gt_b, high, &[], low, &[]);
        self.b.seal_block(high);
        self.b.seal_block(low);

        self.b.switch_to_block(high);
        let r = self.tanh_high(ax, w);
        self.b.ins().jump(join, &[r.into()]);

        self.b.switch_to_block(low);
        let r = self.tanh_low(ax, w);
        self.b.ins().jump(join, &[r.into()]);

        self.b.seal_block(join);
        self.b.switch_to_block(join);
        let neg = self.b.ins().fneg(result);
        self.sel(sign, neg, result)
    }

    /// expm1's primary range: `hfx = 0.5*x; hxs = x*hfx;
    /// r1 = 1 + hxs*(Q1 + hxs*(Q2 + hxs*(Q3 + hxs*(Q4 + hxs*Q5)))); t = 3 - r1*hfx;
    /// e = hxs*((r1 - t)/(6 - x*t))`. Returns `(hxs, e)`.
    fn expm1_core(&mut self, xr: Value) -> (Value, Value) {
        const Q1: f64 = -3.33333333333331316428e-02;
        const Q2: f64 = 1.58730158725481460165e-03;
        const Q3: f64 = -7.93650757867487942473e-05;
        const Q4: f64 = 4.00821782732936239552e-06;
        const Q5: f64 = -2.01099218183624371326e-07;
        let hfx = self.kmul(0.5, xr);
        let hxs = self.mul(xr, hfx);
        let r1 = self.kmul_after(hxs, Q5);
        let r1 = self.kadd(Q4, r1);
        let r1 = self.mul(hxs, r1);
        let r1 = self.kadd(Q3, r1);
        let r1 = self.mul(hxs, r1);
        let r1 = self.kadd(Q2, r1);
        let r1 = self.mul(hxs, r1);
        let r1 = self.kadd(Q1, r1);
        let r1 = self.mul(hxs, r1);
        let r1 = self.kadd(1.0, r1);
        let rh = self.mul(r1, hfx);
        let t = self.ksub(3.0, rh);
        let num = self.sub(r1, t);
        let xt = self.mul(xr, t);
        let den = self.ksub(6.0, xt);
        let q = self.div(num, den);
        let e = self.mul(hxs, q);
        (hxs, e)
    }

    /// tanh(|x|) for |x| > log(5/3)/2 ~= 0.2554 (and NaN): `1 - 0/x` above 20, else
    /// `t = expm1(2x)` and `1 - 2/(t + 2)` above log(3)/2, `t/(t + 2)` below. The three
    /// exclusive divisions share one `fdiv` with selected operands.
    fn tanh_high(&mut self, ax: Value, w: Value) -> Value {
        const LN2_HI: f64 = 6.93147180369123816490e-01;
        const LN2_LO: f64 = 1.90821492927058770002e-10;
        const INVLN2: f64 = 1.44269504088896338700e+00;
        let gt_big = self.icmp(IntCC::UnsignedGreaterThan, w, 0x4034_0000); // > 20 or NaN
        let gt_a = self.icmp(IntCC::UnsignedGreaterThan, w, 0x3fe1_93ea); // > log(3)/2

        // expm1(y), y = 2|x| in (0.51, 40] (values above only feed the unselected result):
        // always reduced, k >= 1. Below 1.5 ln2 the crate takes k = 1 with hi = y - LN2_HI and
        // lo = LN2_LO, which are its general formulas at t = 1.0 exactly.
        let y = self.kmul(2.0, ax);
        let yb = self.bits(y);
        let hy = self.high_word(yb);
        let near = self.icmp(IntCC::UnsignedLessThan, hy, 0x3ff0_a2b2);
        let iy = self.kmul(INVLN2, y);
        let kx = self.addk(iy, 0.5);
        let k_far = self.trunc_i32(kx);
        let one = self.i(1);
        let k = self.sel(near, one, k_far);
        let t = self.float_of_int(k);
        let p = self.kmul_after(t, LN2_HI);
        let hi = self.sub(y, p);
        let lo = self.kmul_after(t, LN2_LO);
        let xr = self.sub(hi, lo);
        let hmx = self.sub(hi, xr);
        let c = self.sub(hmx, lo);
        let (hxs, e) = self.expm1_core(xr);
        // e = x*(e - c) - c; e -= hxs
        let ec = self.sub(e, c);
        let ec = self.mul(xr, ec);
        let ec = self.sub(ec, c);
        let e = self.sub(ec, hxs);
        let xme = self.sub(xr, e);
        // k == 1: x < -0.25 ? -2*(e - (x + 0.5)) : 1 + 2*(x - e)
        let xh = self.addk(xr, 0.5);
        let a = self.sub(e, xh);
        let a = self.kmul(-2.0, a);
        let b2 = self.kmul(2.0, xme);
        let b2 = self.kadd(1.0, b2);
        let lt = self.fcmp(FloatCC::LessThan, xr, -0.25);
        let res_k1 = self.sel(lt, a, b2);
        // k > 56 (k <= 58 here, never 1024): (x - e + 1) * 2^k - 1.
        let twopk = self.pow2(0x3ff, k, false);
        let y1 = self.addk(xme, 1.0);
        let y1 = self.mul(y1, twopk);
        let res_out = self.subk(y1, 1.0);
        // 2 <= k <= 56: k < 20 ? (x - e + (1 - 2^-k)) * 2^k : (x - (e + 2^-k) + 1) * 2^k
        let uf = self.pow2(0x3ff, k, true);
        let one_uf = self.ksub(1.0, uf);
        let lt20 = self.add(xme, one_uf);
        let lt20 = self.mul(lt20, twopk);
        let euf = self.add(e, uf);
        let ge20 = self.sub(xr, euf);
        let ge20 = self.addk(ge20, 1.0);
        let ge20 = self.mul(ge20, twopk);
        let k_lt20 = self.icmp(IntCC::SignedLessThan, k, 20);
        let res_in = self.sel(k_lt20, lt20, ge20);
        let k_big = self.icmp(IntCC::SignedGreaterThan, k, 56);
        let r = self.sel(k_big, res_out, res_in);
        let is_k1 = self.icmp(IntCC::Equal, k, 1);
        let tm = self.sel(is_k1, res_k1, r);

        // 0/x (|x| > 20), 2/(t + 2) (> log(3)/2), t/(t + 2) (the rest).
        let t2 = self.addk(tm, 2.0);
        let two = self.f(2.0);
        let zero = self.f(0.0);
        let num = self.sel(gt_a, two, tm);
        let num = self.sel(gt_big, zero, num);
        let den = self.sel(gt_big, ax, t2);
        let q = self.div(num, den);
        let one_minus = self.ksub(1.0, q);
        self.sel(gt_a, one_minus, q)
    }

    /// tanh(|x|) for |x| <= log(5/3)/2: `t = expm1(-2x); -t/(t + 2)` for normal x, x itself
    /// for subnormals.
    fn tanh_low(&mut self, ax: Value, w: Value) -> Value {
        const LN2_HI: f64 = 6.93147180369123816490e-01;
        const LN2_LO: f64 = 1.90821492927058770002e-10;
        // expm1(y), y = -2|x| in [-0.511, 0]: reduced (k = -1, hi = y + LN2_HI, lo = -LN2_LO)
        // above 0.5 ln2, y itself below 2^-54, else k = 0.
        let y = self.kmul(-2.0, ax);
        let yb = self.bits(y);
        let hw = self.high_word(yb);
        let hy = self.b.ins().band_imm_s(hw, 0x7fff_ffff);
        let reduce = self.icmp(IntCC::UnsignedGreaterThan, hy, 0x3fd6_2e42);
        let hi = self.addk(y, LN2_HI);
        let lo = self.f(-LN2_LO);
        let x_red = self.sub(hi, lo);
        let hmx = self.sub(hi, x_red);
        let c_red = self.sub(hmx, lo);
        let xr = self.sel(reduce, x_red, y);
        let (hxs, e) = self.expm1_core(xr);
        // k == 0: x - (x*e - hxs)
        let xe = self.mul(xr, e);
        let xe = self.sub(xe, hxs);
        let res_k0 = self.sub(xr, xe);
        // k == -1: e = x*(e - c) - c; e -= hxs; 0.5*(x - e) - 0.5
        let ec = self.sub(e, c_red);
        let ec = self.mul(xr, ec);
        let ec = self.sub(ec, c_red);
        let e1 = self.sub(ec, hxs);
        let xme = self.sub(xr, e1);
        let res_km1 = self.kmul(0.5, xme);
        let res_km1 = self.subk(res_km1, 0.5);
        let t = self.sel(reduce, res_km1, res_k0);
        let tiny = self.icmp(IntCC::UnsignedLessThan, hy, 0x3c90_0000);
        let t = self.sel(tiny, y, t);
        let neg_t = self.b.ins().fneg(t);
        let t2 = self.addk(t, 2.0);
        let q = self.div(neg_t, t2);
        let normal = self.icmp(IntCC::UnsignedGreaterThanOrEqual, w, 0x0010_0000);
        self.sel(normal, q, ax)
    }
}
