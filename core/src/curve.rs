//! Parametric target curves `r(s, t)` (eqs. 9-13): text expressions, their derivatives, and the
//! global closest point `s*(p, t) = argmin_s |p - r(s, t)|` of eq. 9.
//!
//! # Units
//!
//! `r` is in metres and `t` in seconds. The parameter `s` carries no unit (an angle in radians for
//! the paper's curves), so `dr/ds` and `d2r/ds2` are in metres per unit of `s`, written m, and
//! `dr/dt`, `d2r/dsdt` in m/s. The field uses `dr/ds` only through `T/|T|` (eq. 13), so the speed
//! of the parameterisation never reaches the field; `dr/dt` enters `Phi_T` as a velocity.
//!
//! # Expressions
//!
//! Each component is an [exmex](https://docs.rs/exmex) expression in `s` and `t`, for example
//! `2*sin(0.5*t) + 0.05*(10*cos(s))^2`. Operators: `+ - * / ^`; functions `sin cos tan asin acos
//! atan sinh cosh tanh asinh acosh atanh exp ln log log2 log10 sqrt cbrt abs signum floor ceil
//! round trunc fract`, and `atan2(y, x)`, `min(a, b)`, `max(a, b)`; constants `PI`/`π`, `TAU`/`τ`,
//! `E`/`e`. Any whitespace counts as a space. No other names are allowed ([`check_expression`]).
//! Precedence is exmex's: a prefix operator (`-`, a function) binds to the operand right after it,
//! so `-s^2` is `(-s)^2` and `sin s^2` is `(sin s)^2`; write `-(s^2)`.
//!
//! # Evaluation and derivatives
//!
//! exmex checks and parses each component ([`check_expression`]) and is the reference evaluator.
//! Evaluating through exmex costs about 100 ns per expression, too slow for a 10 µs outer loop,
//! so each component is also compiled once into a small tape (constants folded, `x^n` with
//! integer `n` as `powi`), checked against exmex at 24 points (`s` across the range, `t` in
//! `{0.137, 1.371, 7.913}`, away from round numbers where piecewise functions jump). `dr/ds`,
//! `d2r/ds2`, `dr/dt` and `d2r/dsdt` are derived symbolically on the tape by the chain rule
//! (every exmex function has a rule; `abs` gives `signum`, so `+1` at exactly 0; `floor` and the
//! like give 0; `min`/`max` the slope of the smaller/larger argument), and each is checked against
//! a central difference of the expression one order lower at the same points. All tapes of the
//! three components are merged with common subexpressions shared (`cos(s)` is computed once for
//! `r`, `dr/ds` and `d2r/ds2` of all components). Expressions that depend on neither `s` nor `t`
//! (`"0"`, `"2*PI"`, the `s`-derivative of `"2*sin(t)"`) are constants. Evaluation does not
//! allocate (a stack buffer; tapes over 512 nodes use a heap one).
//!
//! Fallbacks, per component and per derivative: a component the compiler does not read, or whose
//! tape disagrees with exmex, is evaluated by exmex with all its derivatives by central
//! differences; a symbolic derivative that disagrees with its central difference (beyond 1e-5) is
//! replaced by it. Central differences use the step `6e-6 max(1, |x|)` on a symbolic expression
//! (error about 1e-10 relative) and `1.2e-4 max(1, |x|)` per level when differencing a difference
//! (error about 1e-8); at a kink they return the mean of the one-sided slopes.
//!
//! exmex's own symbolic `partial` needs its `partial` cargo feature, which this workspace does not
//! enable; differentiating the tape instead needs no feature and yields smaller, shared
//! derivative tapes.
//!
//! # Closest point
//!
//! [`Curve::closest_global`] samples the range and refines the best sampled local minima with
//! bracketed, safeguarded Newton: global up to the sampling resolution (`samples` points over the
//! range). [`Curve::refine`] is the local search; [`ClosestPointTracker`] certifies a warm-started
//! local search against cached samples and falls back to the global one.

use std::collections::HashMap;
use std::fmt;

use exmex::prelude::*;
use exmex::{FloatOpsFactory, MakeOperators};
use nalgebra::Vector3;

use crate::scenario::{CurveSpec, Direction};

/// The curve and its derivatives at one (s, t).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub s: f64,
    /// m
    pub r: Vector3<f64>,
    /// m (per unit of `s`)
    pub dr_ds: Vector3<f64>,
    /// m (per unit of `s` squared)
    pub d2r_ds2: Vector3<f64>,
    /// m/s
    pub dr_dt: Vector3<f64>,
    /// m/s (per unit of `s`): the derivative of `dr_dt` in `s`, for feed-forward Jacobians.
    pub d2r_dsdt: Vector3<f64>,
}

/// Relative step of a central difference of a symbolic expression (about `eps^(1/3)`).
const FD_STEP_1: f64 = 6e-6;
/// Relative step per level of a central difference of a central difference (about `eps^(1/4)`).
const FD_STEP_2: f64 = 1.2e-4;
/// A compiled tape must match exmex to this relative error at every check point ...
const TAPE_CHECK_TOLERANCE: f64 = 1e-9;
/// ... and a symbolic derivative a central difference to this one.
const DERIVATIVE_CHECK_TOLERANCE: f64 = 1e-5;
/// Times of the checks, away from round numbers where piecewise functions jump, s.
const PROBE_T: [f64; 3] = [0.137, 1.371, 7.913];
/// Sampled local minima that `closest_global` refines.
const GLOBAL_CANDIDATES: usize = 3;
/// Iteration caps of the two Newton searches (both converge in a handful when started close).
const BRACKETED_MAX_ITER: usize = 80;
const REFINE_MAX_ITER: usize = 100;
/// Step halvings `refine` tries before it declares a point converged.
const REFINE_MAX_HALVINGS: usize = 60;
/// Largest single `refine` step, as a fraction of the range.
const REFINE_MAX_STEP: f64 = 1.0 / 16.0;

/// Tracker: the tracked zone may span at most this many samples ...
const TRACK_MAX_ZONE: usize = 24;
/// ... the anchor is renewed at least every this many calls ...
const TRACK_REFRESH_CALLS: u32 = 100;
/// ... and at least every this many seconds of curve time (the cost of a local call grows with
/// the age of the anchor: 0.25 s was fastest on the paper's run at 100 Hz).
const TRACK_MAX_AGE: f64 = 0.25;
/// Tracker: arc length of a segment is taken as at most this times its chord.
const TRACK_ARC_FACTOR: f64 = 1.25;
/// Tracker: `|dr/dt|` and `|d2r/dsdt|` are taken as at most this times their largest values
/// sampled over the samples at `TRACK_MOTION_TIMES + 1` times spanning `2 TRACK_MAX_AGE`.
const TRACK_SPEED_FACTOR: f64 = 1.5;
const TRACK_MOTION_TIMES: usize = 8;

// ---- compiled expressions ----------------------------------------------------------------------

/// Prefix operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Un {
    Neg,
    Abs,
    Signum,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Sinh,
    Cosh,
    Tanh,
    Asinh,
    Acosh,
    Atanh,
    Floor,
    Round,
    Ceil,
    Trunc,
    Fract,
    Exp,
    Sqrt,
    Cbrt,
    Ln,
    Log2,
    Log10,
}

impl Un {
    fn from_name(name: &str) -> Option<Un> {
        Some(match name {
            "abs" => Un::Abs,
            "signum" => Un::Signum,
            "sin" => Un::Sin,
            "cos" => Un::Cos,
            "tan" => Un::Tan,
            "asin" => Un::Asin,
            "acos" => Un::Acos,
            "atan" => Un::Atan,
            "sinh" => Un::Sinh,
            "cosh" => Un::Cosh,
            "tanh" => Un::Tanh,
            "asinh" => Un::Asinh,
            "acosh" => Un::Acosh,
            "atanh" => Un::Atanh,
            "floor" => Un::Floor,
            "round" => Un::Round,
            "ceil" => Un::Ceil,
            "trunc" => Un::Trunc,
            "fract" => Un::Fract,
            "exp" => Un::Exp,
            "sqrt" => Un::Sqrt,
            "cbrt" => Un::Cbrt,
            "ln" | "log" => Un::Ln,
            "log2" => Un::Log2,
            "log10" => Un::Log10,
            _ => return None,
        })
    }

    #[inline]
    fn apply(self, x: f64) -> f64 {
        match self {
            Un::Neg => -x,
            Un::Abs => x.abs(),
            Un::Signum => x.signum(),
            Un::Sin => x.sin(),
            Un::Cos => x.cos(),
            Un::Tan => x.tan(),
            Un::Asin => x.asin(),
            Un::Acos => x.acos(),
            Un::Atan => x.atan(),
            Un::Sinh => x.sinh(),
            Un::Cosh => x.cosh(),
            Un::Tanh => x.tanh(),
            Un::Asinh => x.asinh(),
            Un::Acosh => x.acosh(),
            Un::Atanh => x.atanh(),
            Un::Floor => x.floor(),
            Un::Round => x.round(),
            Un::Ceil => x.ceil(),
            Un::Trunc => x.trunc(),
            Un::Fract => x.fract(),
            Un::Exp => x.exp(),
            Un::Sqrt => x.sqrt(),
            Un::Cbrt => x.cbrt(),
            Un::Ln => x.ln(),
            Un::Log2 => x.log2(),
            Un::Log10 => x.log10(),
        }
    }
}

/// Binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Atan2,
    Min,
    Max,
}

impl Bin {
    #[inline]
    fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            Bin::Add => a + b,
            Bin::Sub => a - b,
            Bin::Mul => a * b,
            Bin::Div => a / b,
            Bin::Pow => a.powf(b),
            Bin::Atan2 => a.atan2(b),
            Bin::Min => a.min(b),
            Bin::Max => a.max(b),
        }
    }
}

/// One tape instruction; operands are indices of earlier instructions.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Node {
    Num(f64),
    S,
    T,
    Un(Un, u32),
    Bin(Bin, u32, u32),
    Powi(i32, u32),
}

impl Node {
    fn key(&self) -> (u8, u64, u32, u32) {
        match *self {
            Node::Num(x) => (0, x.to_bits(), 0, 0),
            Node::S => (1, 0, 0, 0),
            Node::T => (2, 0, 0, 0),
            Node::Un(op, a) => (3, op as u64, a, 0),
            Node::Bin(op, a, b) => (4, op as u64, a, b),
            Node::Powi(n, a) => (5, n as u64, a, 0),
        }
    }
}

/// Builds tapes with constant folding and common subexpressions shared.
#[derive(Default)]
struct Builder {
    nodes: Vec<Node>,
    index: HashMap<(u8, u64, u32, u32), u32>,
}

impl Builder {
    fn intern(&mut self, node: Node) -> u32 {
        if let Some(&i) = self.index.get(&node.key()) {
            return i;
        }
        let i = self.nodes.len() as u32;
        self.nodes.push(node);
        self.index.insert(node.key(), i);
        i
    }

    fn num(&mut self, x: f64) -> u32 {
        self.intern(Node::Num(x))
    }

    fn constant(&self, i: u32) -> Option<f64> {
        match self.nodes[i as usize] {
            Node::Num(x) => Some(x),
            _ => None,
        }
    }

    fn is_zero(&self, i: u32) -> bool {
        self.constant(i) == Some(0.0)
    }

    fn un(&mut self, op: Un, a: u32) -> u32 {
        match (self.nodes[a as usize], op) {
            (Node::Num(x), _) => self.num(op.apply(x)),
            (Node::Un(Un::Neg, b), Un::Neg) => b,
            _ => self.intern(Node::Un(op, a)),
        }
    }

    fn powi(&mut self, n: i32, a: u32) -> u32 {
        match (self.constant(a), n) {
            (Some(x), _) => self.num(x.powi(n)),
            (None, 0) => self.num(1.0),
            (None, 1) => a,
            (None, 2) => self.intern(Node::Bin(Bin::Mul, a, a)),
            (None, _) => self.intern(Node::Powi(n, a)),
        }
    }

    /// With the usual symbolic simplifications (`0 x = 0`, `x + 0 = x`, `x^2 = x x`, ...).
    fn bin(&mut self, op: Bin, a: u32, b: u32) -> u32 {
        match (self.constant(a), self.constant(b), op) {
            (Some(x), Some(y), _) => self.num(op.apply(x, y)),
            (_, Some(0.0), Bin::Mul) | (Some(0.0), _, Bin::Mul | Bin::Div) => self.num(0.0),
            (_, Some(1.0), Bin::Mul | Bin::Div | Bin::Pow) => a,
            (Some(1.0), _, Bin::Mul) => b,
            (_, Some(0.0), Bin::Add | Bin::Sub) => a,
            (Some(0.0), _, Bin::Add) => b,
            (Some(0.0), _, Bin::Sub) => self.un(Un::Neg, b),
            (_, Some(y), Bin::Pow) if y.fract() == 0.0 && y.abs() <= 64.0 => self.powi(y as i32, a),
            // Commutative: one order, so that `a b` and `b a` are shared.
            _ if matches!(op, Bin::Add | Bin::Mul | Bin::Min | Bin::Max) && b < a => {
                self.intern(Node::Bin(op, b, a))
            }
            _ => self.intern(Node::Bin(op, a, b)),
        }
    }

    /// Copies a tape in, returning its result's index here.
    fn import(&mut self, nodes: &[Node]) -> u32 {
        let mut map: Vec<u32> = Vec::with_capacity(nodes.len());
        for node in nodes {
            let i = match *node {
                Node::Num(x) => self.num(x),
                Node::S | Node::T => self.intern(*node),
                Node::Un(op, a) => self.un(op, map[a as usize]),
                Node::Bin(op, a, b) => self.bin(op, map[a as usize], map[b as usize]),
                Node::Powi(n, a) => self.powi(n, map[a as usize]),
            };
            map.push(i);
        }
        map.last().copied().unwrap_or_else(|| self.num(f64::NAN))
    }

    /// The partial derivative of node `root` in `v`, by the chain rule over the nodes in order
    /// (iterative: no recursion, however deep the expression).
    fn derivative(&mut self, root: u32, v: Var) -> u32 {
        let n = root as usize + 1;
        let mut d: Vec<u32> = Vec::with_capacity(n);
        for i in 0..n {
            let di = match self.nodes[i] {
                Node::Num(_) => self.num(0.0),
                Node::S => self.num(if v == Var::S { 1.0 } else { 0.0 }),
                Node::T => self.num(if v == Var::T { 1.0 } else { 0.0 }),
                Node::Un(op, a) => {
                    let da = d[a as usize];
                    if self.is_zero(da) {
                        da
                    } else {
                        self.chain_un(op, a, i as u32, da)
                    }
                }
                Node::Bin(op, a, b) => {
                    let (da, db) = (d[a as usize], d[b as usize]);
                    if self.is_zero(da) && self.is_zero(db) {
                        da
                    } else {
                        self.chain_bin(op, a, b, i as u32, da, db)
                    }
                }
                Node::Powi(k, a) => {
                    let p = self.powi(k - 1, a);
                    let k = self.num(f64::from(k));
                    let outer = self.bin(Bin::Mul, k, p);
                    self.bin(Bin::Mul, outer, d[a as usize])
                }
            };
            d.push(di);
        }
        d[root as usize]
    }

    /// `d op(a)` for `val = op(a)` and `da = d a`.
    fn chain_un(&mut self, op: Un, a: u32, val: u32, da: u32) -> u32 {
        let one = self.num(1.0);
        let square = |b: &mut Builder, x: u32| b.bin(Bin::Mul, x, x);
        // 1 / sqrt(c0 + c1 a^2)
        let inv_sqrt = |b: &mut Builder, c0: f64, c1: f64| {
            let a2 = square(b, a);
            let (c0, c1) = (b.num(c0), b.num(c1));
            let t = b.bin(Bin::Mul, c1, a2);
            let r = b.bin(Bin::Add, c0, t);
            let q = b.un(Un::Sqrt, r);
            b.bin(Bin::Div, one, q)
        };
        let outer = match op {
            Un::Neg => return self.un(Un::Neg, da),
            Un::Fract => return da,
            // Piecewise constant: zero wherever the derivative exists.
            Un::Signum | Un::Floor | Un::Round | Un::Ceil | Un::Trunc => return self.num(0.0),
            Un::Abs => self.un(Un::Signum, a),
            Un::Sin => self.un(Un::Cos, a),
            Un::Cos => {
                let sin = self.un(Un::Sin, a);
                self.un(Un::Neg, sin)
            }
            Un::Tan => {
                let v2 = square(self, val);
                self.bin(Bin::Add, one, v2)
            }
            Un::Asin => inv_sqrt(self, 1.0, -1.0),
            Un::Acos => {
                let q = inv_sqrt(self, 1.0, -1.0);
                self.un(Un::Neg, q)
            }
            Un::Atan => {
                let a2 = square(self, a);
                let r = self.bin(Bin::Add, one, a2);
                self.bin(Bin::Div, one, r)
            }
            Un::Sinh => self.un(Un::Cosh, a),
            Un::Cosh => self.un(Un::Sinh, a),
            Un::Tanh => {
                let v2 = square(self, val);
                self.bin(Bin::Sub, one, v2)
            }
            Un::Asinh => inv_sqrt(self, 1.0, 1.0),
            Un::Acosh => inv_sqrt(self, -1.0, 1.0),
            Un::Atanh => {
                let a2 = square(self, a);
                let r = self.bin(Bin::Sub, one, a2);
                self.bin(Bin::Div, one, r)
            }
            Un::Exp => val,
            Un::Sqrt => {
                let half = self.num(0.5);
                self.bin(Bin::Div, half, val)
            }
            Un::Cbrt => {
                let v2 = square(self, val);
                let third = self.num(1.0 / 3.0);
                self.bin(Bin::Div, third, v2)
            }
            Un::Ln => return self.bin(Bin::Div, da, a),
            Un::Log2 | Un::Log10 => {
                let base = if op == Un::Log2 { 2.0_f64 } else { 10.0 };
                let ln_base = self.num(base.ln());
                let r = self.bin(Bin::Mul, a, ln_base);
                return self.bin(Bin::Div, da, r);
            }
        };
        self.bin(Bin::Mul, outer, da)
    }

    /// `d (a op b)` for `val = a op b`.
    fn chain_bin(&mut self, op: Bin, a: u32, b: u32, val: u32, da: u32, db: u32) -> u32 {
        match op {
            Bin::Add => self.bin(Bin::Add, da, db),
            Bin::Sub => self.bin(Bin::Sub, da, db),
            Bin::Mul if a == b => {
                let two = self.num(2.0);
                let x = self.bin(Bin::Mul, two, a);
                self.bin(Bin::Mul, x, da)
            }
            Bin::Mul => {
                let x = self.bin(Bin::Mul, da, b);
                let y = self.bin(Bin::Mul, a, db);
                self.bin(Bin::Add, x, y)
            }
            Bin::Div => {
                // (da - (a / b) db) / b
                let q = self.bin(Bin::Mul, val, db);
                let n = self.bin(Bin::Sub, da, q);
                self.bin(Bin::Div, n, b)
            }
            Bin::Pow if self.is_zero(db) => {
                // b a^(b - 1) da
                let one = self.num(1.0);
                let bm1 = self.bin(Bin::Sub, b, one);
                let p = self.bin(Bin::Pow, a, bm1);
                let outer = self.bin(Bin::Mul, b, p);
                self.bin(Bin::Mul, outer, da)
            }
            Bin::Pow => {
                // a^b (db ln a + b da / a)
                let ln = self.un(Un::Ln, a);
                let t1 = self.bin(Bin::Mul, db, ln);
                let q = self.bin(Bin::Div, da, a);
                let t2 = self.bin(Bin::Mul, b, q);
                let sum = self.bin(Bin::Add, t1, t2);
                self.bin(Bin::Mul, val, sum)
            }
            Bin::Atan2 => {
                // (b da - a db) / (a^2 + b^2), for atan2(a, b)
                let x = self.bin(Bin::Mul, b, da);
                let y = self.bin(Bin::Mul, a, db);
                let n = self.bin(Bin::Sub, x, y);
                let a2 = self.bin(Bin::Mul, a, a);
                let b2 = self.bin(Bin::Mul, b, b);
                let r = self.bin(Bin::Add, a2, b2);
                self.bin(Bin::Div, n, r)
            }
            Bin::Min | Bin::Max if da == db => da,
            Bin::Min | Bin::Max => {
                // min, max = (a + b) / 2 -+ |a - b| / 2
                let half = self.num(0.5);
                let sum = self.bin(Bin::Add, da, db);
                let mean = self.bin(Bin::Mul, half, sum);
                let diff = self.bin(Bin::Sub, a, b);
                let sign = self.un(Un::Signum, diff);
                let ddiff = self.bin(Bin::Sub, da, db);
                let t = self.bin(Bin::Mul, sign, ddiff);
                let t = self.bin(Bin::Mul, half, t);
                let combine = if op == Bin::Min { Bin::Sub } else { Bin::Add };
                self.bin(combine, mean, t)
            }
        }
    }

    /// The nodes `roots` need, in order, with `roots` renumbered.
    fn extract(&self, roots: &mut [u32]) -> Vec<Node> {
        let mut used = vec![false; self.nodes.len()];
        for &r in roots.iter() {
            used[r as usize] = true;
        }
        for i in (0..self.nodes.len()).rev() {
            if used[i] {
                match self.nodes[i] {
                    Node::Un(_, a) | Node::Powi(_, a) => used[a as usize] = true,
                    Node::Bin(_, a, b) => {
                        used[a as usize] = true;
                        used[b as usize] = true;
                    }
                    _ => {}
                }
            }
        }
        let mut new_index = vec![u32::MAX; self.nodes.len()];
        let mut out = Vec::new();
        for (i, node) in self.nodes.iter().enumerate() {
            if !used[i] {
                continue;
            }
            new_index[i] = out.len() as u32;
            let at = |j: u32| new_index[j as usize];
            out.push(match *node {
                Node::Un(op, a) => Node::Un(op, at(a)),
                Node::Powi(n, a) => Node::Powi(n, at(a)),
                Node::Bin(op, a, b) => Node::Bin(op, at(a), at(b)),
                other => other,
            });
        }
        for r in roots.iter_mut() {
            *r = new_index[*r as usize];
        }
        out
    }
}

/// Recursive descent over exmex's grammar: binary `^` (tightest), `/`, `*`, `-`, `+`, all left
/// associative; a prefix operator binds to the operand right after it; `atan2`, `min`, `max` in
/// call syntax. Returns `None` on anything else (the caller then keeps exmex's evaluator).
struct Parser<'a> {
    chars: Vec<char>,
    pos: usize,
    /// Nesting depth, bounded so that no input can exhaust the stack.
    depth: usize,
    b: &'a mut Builder,
}

/// Deeper expressions are left to exmex.
const PARSER_MAX_DEPTH: usize = 200;

impl Parser<'_> {
    fn peek(&mut self) -> Option<char> {
        while self.chars.get(self.pos) == Some(&' ') {
            self.pos += 1;
        }
        self.chars.get(self.pos).copied()
    }

    fn eat(&mut self, c: char) -> Option<()> {
        (self.peek()? == c).then(|| self.pos += 1)
    }

    fn expr(&mut self, min_prio: u8) -> Option<u32> {
        let mut lhs = self.prefix()?;
        while let Some(c) = self.peek() {
            let (op, prio) = match c {
                '+' => (Bin::Add, 0),
                '-' => (Bin::Sub, 1),
                '*' => (Bin::Mul, 2),
                '/' => (Bin::Div, 3),
                '^' => (Bin::Pow, 4),
                _ => break,
            };
            if prio < min_prio {
                break;
            }
            self.pos += 1;
            let rhs = self.expr(prio + 1)?;
            lhs = self.b.bin(op, lhs, rhs);
        }
        Some(lhs)
    }

    fn prefix(&mut self) -> Option<u32> {
        self.depth += 1;
        let result = if self.depth > PARSER_MAX_DEPTH {
            None
        } else {
            self.prefix_inner()
        };
        self.depth -= 1;
        result
    }

    fn prefix_inner(&mut self) -> Option<u32> {
        let c = self.peek()?;
        if c == '-' || c == '+' {
            self.pos += 1;
            let a = self.prefix()?;
            return Some(if c == '-' { self.b.un(Un::Neg, a) } else { a });
        }
        if c == '(' {
            self.pos += 1;
            let e = self.expr(0)?;
            self.eat(')')?;
            return Some(e);
        }
        if c == '{' {
            let len = self.chars[self.pos..].iter().position(|&c| c == '}')?;
            let name: String = self.chars[self.pos + 1..self.pos + len].iter().collect();
            self.pos += len + 1;
            return self.variable(&name);
        }
        if c.is_ascii_digit() || c == '.' {
            let start = self.pos;
            while self
                .chars
                .get(self.pos)
                .is_some_and(|c| c.is_ascii_digit() || *c == '.')
            {
                self.pos += 1;
            }
            let text: String = self.chars[start..self.pos].iter().collect();
            let dots = text.matches('.').count();
            if dots > 1 || text == "." {
                return None;
            }
            return Some(self.b.num(text.parse().ok()?));
        }
        if !is_name_start(c) {
            return None;
        }
        let start = self.pos;
        while self.chars.get(self.pos).copied().is_some_and(is_name_char) {
            self.pos += 1;
        }
        let name: String = self.chars[start..self.pos].iter().collect();
        match name.as_str() {
            "s" | "t" => self.variable(&name),
            "PI" | "π" => Some(self.b.num(std::f64::consts::PI)),
            "TAU" | "τ" => Some(self.b.num(std::f64::consts::TAU)),
            "E" | "e" => Some(self.b.num(std::f64::consts::E)),
            "atan2" | "min" | "max" => {
                let op = match name.as_str() {
                    "atan2" => Bin::Atan2,
                    "min" => Bin::Min,
                    _ => Bin::Max,
                };
                self.eat('(')?;
                let a = self.expr(0)?;
                self.eat(',')?;
                let b = self.expr(0)?;
                self.eat(')')?;
                Some(self.b.bin(op, a, b))
            }
            _ => {
                let op = Un::from_name(&name)?;
                let a = self.prefix()?;
                Some(self.b.un(op, a))
            }
        }
    }

    fn variable(&mut self, name: &str) -> Option<u32> {
        match name {
            "s" => Some(self.b.intern(Node::S)),
            "t" => Some(self.b.intern(Node::T)),
            _ => None,
        }
    }
}

/// A compiled expression; its value is the last node.
#[derive(Clone)]
struct Tape {
    nodes: Vec<Node>,
    /// What it computes, for `Debug`.
    label: String,
}

/// Parses `text` (exmex syntax) into `b`; `None` where this parser does not follow exmex.
fn parse_into(b: &mut Builder, text: &str) -> Option<u32> {
    let mut parser = Parser {
        chars: text.chars().collect(),
        pos: 0,
        depth: 0,
        b,
    };
    let root = parser.expr(0)?;
    parser.peek().is_none().then_some(root)
}

#[inline]
fn eval_node(node: Node, s: f64, t: f64, v: &[f64]) -> f64 {
    match node {
        Node::Num(c) => c,
        Node::S => s,
        Node::T => t,
        Node::Un(op, a) => op.apply(v[a as usize]),
        Node::Bin(op, a, b) => op.apply(v[a as usize], v[b as usize]),
        Node::Powi(n, a) => v[a as usize].powi(n),
    }
}

#[inline]
fn run_nodes(nodes: &[Node], s: f64, t: f64, v: &mut [f64]) {
    for (i, node) in nodes.iter().enumerate() {
        v[i] = eval_node(*node, s, t, v);
    }
}

/// A zeroed buffer of `n` values, on the stack up to 512.
#[inline]
fn with_buffer<R>(n: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    macro_rules! on_stack {
        ($n:expr) => {{
            let mut v = [0.0; $n];
            f(&mut v[..n])
        }};
    }
    match n {
        0..=16 => on_stack!(16),
        17..=32 => on_stack!(32),
        33..=64 => on_stack!(64),
        65..=128 => on_stack!(128),
        129..=512 => on_stack!(512),
        _ => f(&mut vec![0.0; n]),
    }
}

/// Runs a tape and hands its values to `f`.
#[inline]
fn with_values<R>(nodes: &[Node], s: f64, t: f64, f: impl FnOnce(&[f64]) -> R) -> R {
    with_buffer(nodes.len(), |v| {
        run_nodes(nodes, s, t, v);
        f(v)
    })
}

// ---- expressions -------------------------------------------------------------------------------

/// Which variable a derivative is taken in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Var {
    S,
    T,
}

/// The arguments an exmex expression takes, in exmex's (alphabetical) order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Args {
    None,
    S,
    T,
    ST,
}

impl Args {
    fn of(ex: &FlatEx<f64>) -> Option<Args> {
        match ex.var_names() {
            [] => Some(Args::None),
            [a] if a == "s" => Some(Args::S),
            [a] if a == "t" => Some(Args::T),
            [a, b] if a == "s" && b == "t" => Some(Args::ST),
            _ => None,
        }
    }
}

/// One scalar function of `(s, t)`.
#[derive(Clone)]
enum Expr {
    /// Depends on neither `s` nor `t`.
    Const(f64),
    /// Compiled from exmex's text and checked against exmex.
    Tape(Tape),
    /// exmex's own evaluator (boxed: a `FlatEx` is about 20 kB), where no checked tape exists.
    Exmex { ex: Box<FlatEx<f64>>, args: Args },
    /// Central difference of `of` in `wrt`, step `rel_step * max(1, |wrt|)`.
    Diff {
        of: Box<Expr>,
        wrt: Var,
        rel_step: f64,
    },
}

impl fmt::Debug for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Expr::Const(c) => write!(f, "{c}"),
            Expr::Tape(tape) => write!(f, "{} ({} nodes)", tape.label, tape.nodes.len()),
            Expr::Exmex { ex, .. } => write!(f, "exmex: {}", ex.unparse()),
            Expr::Diff { of, wrt, rel_step } => write!(f, "fd_{wrt:?}[{rel_step:e}]({of:?})"),
        }
    }
}

impl Expr {
    /// Evaluates this expression alone (the curve evaluates its merged tapes instead).
    fn eval(&self, s: f64, t: f64) -> f64 {
        match self {
            Expr::Const(c) => *c,
            Expr::Tape(tape) => with_values(&tape.nodes, s, t, |v| v[v.len() - 1]),
            Expr::Exmex { ex, args } => match args {
                Args::None => ex.eval(&[]),
                Args::S => ex.eval(&[s]),
                Args::T => ex.eval(&[t]),
                Args::ST => ex.eval(&[s, t]),
            }
            .unwrap_or(f64::NAN),
            Expr::Diff { of, wrt, rel_step } => {
                let x = match wrt {
                    Var::S => s,
                    Var::T => t,
                };
                let h = rel_step * x.abs().max(1.0);
                let (xp, xm) = (x + h, x - h);
                let (fp, fm) = match wrt {
                    Var::S => (of.eval(xp, t), of.eval(xm, t)),
                    Var::T => (of.eval(s, xp), of.eval(s, xm)),
                };
                (fp - fm) / (xp - xm)
            }
        }
    }

    fn finite_difference(&self, wrt: Var) -> Expr {
        match self {
            Expr::Const(_) => Expr::Const(0.0),
            Expr::Diff { of, wrt: inner, .. } => Expr::Diff {
                of: Box::new(Expr::Diff {
                    of: of.clone(),
                    wrt: *inner,
                    rel_step: FD_STEP_2,
                }),
                wrt,
                rel_step: FD_STEP_2,
            },
            _ => Expr::Diff {
                of: Box::new(self.clone()),
                wrt,
                rel_step: FD_STEP_1,
            },
        }
    }

    fn is_finite_difference(&self) -> bool {
        matches!(self, Expr::Diff { .. })
    }
}

const R: usize = 0;
const DS: usize = 1;
const DSS: usize = 2;
const DT: usize = 3;
const DST: usize = 4;

/// One coordinate of `r(s, t)`: `r`, `dr/ds`, `d2r/ds2`, `dr/dt`, `d2r/dsdt`.
#[derive(Clone, Debug)]
struct Component {
    text: String,
    e: [Expr; 5],
}

impl Component {
    /// Checks and compiles one component. At `probe_s` x `PROBE_T` the compiled value is checked
    /// against exmex and each derivative against a central difference of the expression one
    /// order lower.
    fn parse(name: &str, text: &str, probe_s: &[f64]) -> Result<Component, String> {
        let text = normalise_whitespace(text);
        let fail = |what: String| format!("curve {name} = `{text}`: {what}");
        check_expression(&text).map_err(fail)?;
        let ex = exmex::parse::<f64>(&text).map_err(|e| fail(format!("cannot parse: {e}")))?;
        let args = Args::of(&ex).ok_or_else(|| fail("uses variables other than s, t".into()))?;
        let reference = Expr::Exmex {
            ex: Box::new(ex),
            args,
        };
        let at_probes = |f: &dyn Fn(f64, f64) -> bool| {
            probe_s.iter().all(|&s| PROBE_T.iter().all(|&t| f(s, t)))
        };
        let compiled = Self::compile(&text).filter(|e| {
            at_probes(&|s, t| close(e[R].eval(s, t), reference.eval(s, t), TAPE_CHECK_TOLERANCE))
        });
        let mut e = compiled.unwrap_or_else(|| {
            // exmex's evaluator, derivatives by central differences.
            let ds = reference.finite_difference(Var::S);
            let dss = ds.finite_difference(Var::S);
            let dt = reference.finite_difference(Var::T);
            let dst = dt.finite_difference(Var::S);
            [reference.clone(), ds, dss, dt, dst]
        });
        for (k, lower, wrt) in [
            (DS, R, Var::S),
            (DSS, DS, Var::S),
            (DT, R, Var::T),
            (DST, DT, Var::S),
        ] {
            if e[k].is_finite_difference() {
                continue;
            }
            let fd = e[lower].finite_difference(wrt);
            let scale = |s: f64, t: f64| {
                let x = if wrt == Var::S { s } else { t };
                1.0 + e[lower].eval(s, t).abs() / x.abs().max(1.0)
            };
            let agrees = at_probes(&|s, t| {
                let (a, b) = (e[k].eval(s, t), fd.eval(s, t));
                // Where the expression is not defined there is nothing to check.
                if b.is_nan() {
                    return true;
                }
                close(a, b, DERIVATIVE_CHECK_TOLERANCE)
                    || (a - b).abs() <= DERIVATIVE_CHECK_TOLERANCE * scale(s, t)
            });
            if !agrees {
                e[k] = fd;
            }
        }
        Ok(Component { text, e })
    }

    /// The value and its four derivatives as unchecked tapes; `None` if this parser does not
    /// read `text` (exmex accepts a little more, such as infix `s min 2`).
    fn compile(text: &str) -> Option<[Expr; 5]> {
        let mut b = Builder::default();
        let r = parse_into(&mut b, text)?;
        let ds = b.derivative(r, Var::S);
        let dss = b.derivative(ds, Var::S);
        let dt = b.derivative(r, Var::T);
        let dst = b.derivative(dt, Var::S);
        let labels = ["", "d/ds of ", "d2/ds2 of ", "d/dt of ", "d2/dsdt of "];
        let mut out = [r, ds, dss, dt, dst]
            .into_iter()
            .zip(labels)
            .map(|(root, label)| {
                let mut roots = [root];
                let nodes = b.extract(&mut roots);
                match nodes.as_slice() {
                    [Node::Num(c)] => Expr::Const(*c),
                    _ => Expr::Tape(Tape {
                        nodes,
                        label: format!("{label}{text}"),
                    }),
                }
            });
        Some(std::array::from_fn(|_| {
            out.next().unwrap_or(Expr::Const(f64::NAN))
        }))
    }
}

/// Equal bits, both NaN, or within `tol` relative.
fn close(a: f64, b: f64, tol: f64) -> bool {
    a.to_bits() == b.to_bits()
        || (a.is_nan() && b.is_nan())
        || (a - b).abs() <= tol * a.abs().max(b.abs()).max(1.0)
}

/// Merged tapes computing several outputs; an output that is not a tape is evaluated alone.
#[derive(Clone, Debug)]
struct Plan {
    nodes: Vec<Node>,
    outs: Vec<Out>,
    /// The nodes that depend on `s`: all a scan along `s` at fixed `t` re-evaluates.
    along_s: Vec<u32>,
}

#[derive(Clone, Copy, Debug)]
enum Out {
    Node(u32),
    /// `(component, derivative)`
    Expr(u8, u8),
}

impl Plan {
    fn new(comps: &[Component; 3], which: &[(usize, usize)]) -> Plan {
        let mut b = Builder::default();
        let mut roots = Vec::new();
        let outs_pre: Vec<Option<u32>> = which
            .iter()
            .map(|&(c, k)| {
                let i = match &comps[c].e[k] {
                    Expr::Const(x) => b.num(*x),
                    Expr::Tape(tape) => b.import(&tape.nodes),
                    _ => return None,
                };
                roots.push(i);
                Some(i)
            })
            .collect();
        let nodes = b.extract(&mut roots);
        let mut renumbered = roots.into_iter();
        let outs = which
            .iter()
            .zip(outs_pre)
            .map(|(&(c, k), pre)| match pre {
                Some(_) => Out::Node(renumbered.next().unwrap_or(0)),
                None => Out::Expr(c as u8, k as u8),
            })
            .collect();
        let mut depends = vec![false; nodes.len()];
        for (i, node) in nodes.iter().enumerate() {
            depends[i] = match *node {
                Node::S => true,
                Node::Num(_) | Node::T => false,
                Node::Un(_, a) | Node::Powi(_, a) => depends[a as usize],
                Node::Bin(_, a, b) => depends[a as usize] || depends[b as usize],
            };
        }
        let along_s = (0..nodes.len() as u32)
            .filter(|&i| depends[i as usize])
            .collect();
        Plan {
            nodes,
            outs,
            along_s,
        }
    }
}

// ---- the curve ---------------------------------------------------------------------------------

/// `r`, `dr/ds` and `d2r/ds2` at one point: what the closest-point searches need.
#[derive(Debug, Clone, Copy)]
struct Local {
    r: Vector3<f64>,
    r1: Vector3<f64>,
    r2: Vector3<f64>,
}

impl Local {
    /// `f = |r - p|^2 / 2`, `g = df/ds = (r - p).r'` and `h = dg/ds = |r'|^2 + (r - p).r''`.
    #[inline]
    fn fgh(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        let d = self.r - p;
        (
            0.5 * d.norm_squared(),
            d.dot(&self.r1),
            self.r1.norm_squared() + d.dot(&self.r2),
        )
    }
}

/// A sample of the global search.
#[derive(Debug, Clone, Copy)]
struct Sample {
    s: f64,
    r: Vector3<f64>,
    /// `|r - p|^2`, m^2
    d2: f64,
}

/// A target curve `r(s, t)` over `s` in `[s_min, s_max]`, built from a [`CurveSpec`].
#[derive(Clone, Debug)]
pub struct Curve {
    comps: [Component; 3],
    /// `r`.
    pos: Plan,
    /// `r`, `dr/ds`, `d2r/ds2`.
    local: Plan,
    /// `dr/dt`, `d2r/dsdt`.
    feed_forward: Plan,
    /// `r`, `dr/ds`, `d2r/ds2`, `dr/dt`, `d2r/dsdt`.
    full: Plan,
    s_min: f64,
    s_max: f64,
    closed: bool,
    sign: f64,
    /// Samples of the global search: closed, `s_min + i L / n` for `i < n`; open, `n` points
    /// from `s_min` to `s_max` inclusive.
    samples: usize,
    /// Distance in `s` between samples.
    spacing: f64,
    /// Whether `r` depends on `t` at all.
    moving: bool,
    /// Whether `dr/dt` or `d2r/dsdt` depend on `s` (if not, one sample describes the motion).
    motion_varies_along: bool,
}

impl Curve {
    /// Parses and checks a curve. Errors name the component, the expression and what is wrong.
    ///
    /// Besides parsing, the curve is checked at `t = 0` on the sample points: `r` and all
    /// derivatives finite, `dr/ds` not zero everywhere (a point is not a curve), and for closed
    /// curves `r(s_min) = r(s_max)` within `1e-4` of the curve's extent (the range must be one
    /// period, or the closest point jumps where `s` wraps).
    pub fn from_spec(spec: &CurveSpec) -> Result<Curve, String> {
        if !(spec.s_min.is_finite() && spec.s_max.is_finite() && spec.s_min < spec.s_max) {
            return Err(format!(
                "curve: s_min < s_max (both finite) violated: {} >= {}",
                spec.s_min, spec.s_max
            ));
        }
        if spec.samples < 3 {
            return Err(format!(
                "curve: samples must be at least 3, got {}",
                spec.samples
            ));
        }
        let len = spec.s_max - spec.s_min;
        let probe_s: Vec<f64> = (0..8)
            .map(|k| spec.s_min + len * (k as f64 + 0.37) / 8.0)
            .collect();
        let comps = [
            Component::parse("x", &spec.x, &probe_s)?,
            Component::parse("y", &spec.y, &probe_s)?,
            Component::parse("z", &spec.z, &probe_s)?,
        ];
        let segments = if spec.closed {
            spec.samples
        } else {
            spec.samples - 1
        };
        let each = |ks: &[usize]| -> Vec<(usize, usize)> {
            ks.iter()
                .flat_map(|&k| (0..3).map(move |c| (c, k)))
                .collect()
        };
        let moving = comps
            .iter()
            .any(|c| !matches!(c.e[DT], Expr::Const(v) if v == 0.0));
        let motion_varies_along = comps.iter().any(|c| {
            c.e[DT..=DST].iter().any(|e| match e {
                Expr::Const(_) => false,
                Expr::Tape(tape) => tape.nodes.contains(&Node::S),
                _ => true,
            })
        });
        let curve = Curve {
            motion_varies_along,
            pos: Plan::new(&comps, &each(&[R])),
            local: Plan::new(&comps, &each(&[R, DS, DSS])),
            feed_forward: Plan::new(&comps, &each(&[DT, DST])),
            full: Plan::new(&comps, &each(&[R, DS, DSS, DT, DST])),
            comps,
            s_min: spec.s_min,
            s_max: spec.s_max,
            closed: spec.closed,
            sign: match spec.direction {
                Direction::Increasing => 1.0,
                Direction::Decreasing => -1.0,
            },
            samples: spec.samples,
            spacing: len / segments as f64,
            moving,
        };
        curve.check_at_start()?;
        Ok(curve)
    }

    fn check_at_start(&self) -> Result<(), String> {
        let t = 0.0;
        let mut max_tangent = 0.0_f64;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for i in 0..=self.samples {
            let s = if i == self.samples {
                self.s_max
            } else {
                self.sample_s(i)
            };
            for (name, c) in ["x", "y", "z"].iter().zip(&self.comps) {
                let what = ["its value", "d/ds", "d2/ds2", "d/dt", "d2/dsdt"];
                for (what, e) in what.iter().zip(&c.e) {
                    let v = e.eval(s, t);
                    if !v.is_finite() {
                        return Err(format!(
                            "curve {name} = `{}`: {what} is {v} at s = {s}, t = {t}",
                            c.text
                        ));
                    }
                }
            }
            let p = self.eval(s, t);
            max_tangent = max_tangent.max(p.dr_ds.norm());
            lo = lo.inf(&p.r);
            hi = hi.sup(&p.r);
        }
        if max_tangent == 0.0 {
            return Err("curve: dr/ds is zero at every sample: the curve is a single point".into());
        }
        if self.closed {
            let gap = (self.position(self.s_max, t) - self.position(self.s_min, t)).norm();
            let extent = (hi - lo).norm().max(1.0);
            if gap > 1e-4 * extent {
                return Err(format!(
                    "curve: closed, but r(s_min) and r(s_max) are {gap:.3e} m apart at t = 0: \
                     make [s_min, s_max] one period or set closed = false"
                ));
            }
        }
        Ok(())
    }

    /// The curve and its derivatives at `(s, t)`, with `s` used as given (not wrapped).
    #[inline]
    pub fn eval(&self, s: f64, t: f64) -> CurvePoint {
        let v: [f64; 15] = self.run(&self.full, s, t);
        let vec = |k: usize| Vector3::new(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
        CurvePoint {
            s,
            r: vec(0),
            dr_ds: vec(1),
            d2r_ds2: vec(2),
            dr_dt: vec(3),
            d2r_dsdt: vec(4),
        }
    }

    /// `r(s, t)` only, m: the cheapest evaluation.
    #[inline]
    pub fn position(&self, s: f64, t: f64) -> Vector3<f64> {
        Vector3::from(self.run::<3>(&self.pos, s, t))
    }

    /// `+1.0` for [`Direction::Increasing`], `-1.0` for [`Direction::Decreasing`]: the sign of `H`.
    pub fn direction_sign(&self) -> f64 {
        self.sign
    }

    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// `(s_min, s_max)`.
    pub fn s_range(&self) -> (f64, f64) {
        (self.s_min, self.s_max)
    }

    /// `n` points of the curve at time `t`, for plots, from `s_min` to `s_max` inclusive (so a
    /// closed curve's polyline closes).
    pub fn polyline(&self, t: f64, n: usize) -> Vec<Vector3<f64>> {
        match n {
            0 => Vec::new(),
            1 => vec![self.position(self.s_min, t)],
            _ => (0..n)
                .map(|i| {
                    let s = if i == n - 1 {
                        self.s_max
                    } else {
                        self.s_min + (self.s_max - self.s_min) * i as f64 / (n - 1) as f64
                    };
                    self.position(s, t)
                })
                .collect(),
        }
    }

    /// Global argmin of `|p - r(s, t)|` over the range (eq. 9).
    ///
    /// Samples `r` at the `samples` points of the range, takes the best three sampled local
    /// minima (on open curves the ends count, compared with their one neighbour), refines each
    /// with Newton on `g(s) = (r - p).r'` inside the bracket of its two neighbouring samples (the
    /// bracket shrinks with the sign of `g`; bisection whenever the Newton step leaves the bracket,
    /// `g' <= 0`, or the steps stop shrinking), and keeps the closest (the earlier sample on exact
    /// ties). Never farther than the best sample. Open curves clamp at their ends; closed curves
    /// return `s` in `[s_min, s_max)`.
    ///
    /// Global up to the sampling resolution: two minima within one sample spacing are not told
    /// apart. Where the argmin is not unique (focal points, self-intersections) the result is the
    /// first tied branch, and it jumps between branches as `p` crosses such points, which is the
    /// correct global behaviour. Allocates one buffer of `samples` points.
    pub fn closest_global(&self, p: &Vector3<f64>, t: f64) -> CurvePoint {
        let mut buf = Vec::with_capacity(self.samples);
        self.scan(p, t, &mut buf);
        self.best_of_scan(p, t, &buf)
    }

    /// Local Newton refinement of the closest point, starting at `s0`.
    ///
    /// Newton on `g(s) = (r - p).r'` with `g' = |r'|^2 + (r - p).r''`; a downhill step of 1/16 of
    /// the range where `g' <= 0`; every step at most that long and halved until `|p - r|`
    /// decreases (or, once the decrease is below rounding, until `|g|` does). `s` wraps on closed
    /// curves and is clamped at the ends of open ones (an end is returned when the distance still
    /// decreases past it). Returns a local minimum no farther than `r(s0)`; from a close `s0` it
    /// converges to machine precision in two to four evaluations. Non-finite `s0` starts at
    /// `s_min`.
    pub fn refine(&self, p: &Vector3<f64>, t: f64, s0: f64) -> CurvePoint {
        let s0 = if s0.is_finite() { s0 } else { self.s_min };
        let mut s = self.wrap(s0);
        let mut l = self.local(s, t);
        let (mut f, mut g, mut h) = l.fgh(p);
        let max_step = REFINE_MAX_STEP * (self.s_max - self.s_min);
        for _ in 0..REFINE_MAX_ITER {
            if g == 0.0 || !g.is_finite() {
                break;
            }
            let mut step = if h > 0.0 {
                -g / h
            } else {
                -g.signum() * max_step
            };
            step = step.clamp(-max_step, max_step);
            let tol = self.s_tol(s);
            let noise = {
                let d = (l.r - p).norm();
                8.0 * f64::EPSILON * d * (d + l.r.norm() + p.norm())
            };
            let mut accepted = false;
            for _ in 0..REFINE_MAX_HALVINGS {
                if step.abs() <= tol {
                    break;
                }
                let s_try = self.wrap(s + step);
                if s_try == s {
                    break;
                }
                let l_try = self.local(s_try, t);
                let (f_try, g_try, h_try) = l_try.fgh(p);
                if f_try < f || (f_try <= f + noise && g_try.abs() < g.abs()) {
                    (s, l, f, g, h) = (s_try, l_try, f_try, g_try, h_try);
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        self.complete(s, t, &l)
    }

    // ---- internals -----------------------------------------------------------------------------

    /// Runs a plan: its merged tape, then any output that is not part of it.
    #[inline]
    fn run<const K: usize>(&self, plan: &Plan, s: f64, t: f64) -> [f64; K] {
        let mut out = [0.0; K];
        with_values(&plan.nodes, s, t, |v| {
            for (o, slot) in plan.outs.iter().zip(out.iter_mut()) {
                *slot = match *o {
                    Out::Node(i) => v[i as usize],
                    Out::Expr(c, k) => self.comps[c as usize].e[k as usize].eval(s, t),
                };
            }
        });
        out
    }

    #[inline]
    fn local(&self, s: f64, t: f64) -> Local {
        let v: [f64; 9] = self.run(&self.local, s, t);
        Local {
            r: Vector3::new(v[0], v[1], v[2]),
            r1: Vector3::new(v[3], v[4], v[5]),
            r2: Vector3::new(v[6], v[7], v[8]),
        }
    }

    /// A `CurvePoint` from a `Local` already evaluated at `(s, t)`.
    #[inline]
    fn complete(&self, s: f64, t: f64, l: &Local) -> CurvePoint {
        let v: [f64; 6] = self.run(&self.feed_forward, s, t);
        CurvePoint {
            s,
            r: l.r,
            dr_ds: l.r1,
            d2r_ds2: l.r2,
            dr_dt: Vector3::new(v[0], v[1], v[2]),
            d2r_dsdt: Vector3::new(v[3], v[4], v[5]),
        }
    }

    /// Closed: into `[s_min, s_max)`. Open: clamped to `[s_min, s_max]`. NaN stays NaN.
    #[inline]
    fn wrap(&self, s: f64) -> f64 {
        if s >= self.s_min && s < self.s_max {
            return s;
        }
        if !self.closed {
            return s.clamp(self.s_min, self.s_max);
        }
        let w = self.s_min + (s - self.s_min).rem_euclid(self.s_max - self.s_min);
        if w >= self.s_max {
            self.s_min
        } else {
            w
        }
    }

    /// Convergence tolerance in `s`: a few ulps of the range.
    #[inline]
    fn s_tol(&self, s: f64) -> f64 {
        4.0 * f64::EPSILON * (s.abs() + (self.s_max - self.s_min))
    }

    fn sample_s(&self, i: usize) -> f64 {
        if !self.closed && i + 1 == self.samples {
            self.s_max
        } else {
            self.s_min + i as f64 * self.spacing
        }
    }

    /// The sample nearest to `s` (in `s`).
    fn nearest_sample(&self, s: f64) -> usize {
        // `as` saturates: NaN and negatives give 0.
        let i = ((s - self.s_min) / self.spacing).round() as usize;
        if self.closed {
            i % self.samples
        } else {
            i.min(self.samples - 1)
        }
    }

    /// Neighbouring sample indices (wrapping on closed curves).
    fn prev(&self, i: usize) -> Option<usize> {
        match (i, self.closed) {
            (0, true) => Some(self.samples - 1),
            (0, false) => None,
            _ => Some(i - 1),
        }
    }

    fn next(&self, i: usize) -> Option<usize> {
        match (i + 1 == self.samples, self.closed) {
            (true, true) => Some(0),
            (true, false) => None,
            _ => Some(i + 1),
        }
    }

    /// `r` at every sample: the parts of the position tape that do not depend on `s` are
    /// evaluated once.
    fn scan(&self, p: &Vector3<f64>, t: f64, buf: &mut Vec<Sample>) {
        buf.clear();
        let plan = &self.pos;
        with_buffer(plan.nodes.len(), |v| {
            for i in 0..self.samples {
                let s = self.sample_s(i);
                if i == 0 {
                    run_nodes(&plan.nodes, s, t, v);
                } else {
                    for &k in &plan.along_s {
                        v[k as usize] = eval_node(plan.nodes[k as usize], s, t, v);
                    }
                }
                let mut r = Vector3::zeros();
                for (c, o) in plan.outs.iter().enumerate() {
                    r[c] = match *o {
                        Out::Node(k) => v[k as usize],
                        Out::Expr(c, k) => self.comps[c as usize].e[k as usize].eval(s, t),
                    };
                }
                buf.push(Sample {
                    s,
                    r,
                    d2: (r - p).norm_squared(),
                });
            }
        });
    }

    fn best_of_scan(&self, p: &Vector3<f64>, t: f64, buf: &[Sample]) -> CurvePoint {
        // The best sampled local minima, sorted by distance; ties keep the earlier sample.
        let mut cand = [0usize; GLOBAL_CANDIDATES];
        let mut count = 0;
        for (i, x) in buf.iter().enumerate() {
            let d = x.d2;
            let is_min = d.is_finite()
                && self.prev(i).is_none_or(|j| d <= buf[j].d2)
                && self.next(i).is_none_or(|j| d <= buf[j].d2);
            if !is_min {
                continue;
            }
            let pos = cand[..count]
                .iter()
                .position(|&j| buf[j].d2 > d)
                .unwrap_or(count);
            if pos < GLOBAL_CANDIDATES {
                cand.copy_within(pos..GLOBAL_CANDIDATES - 1, pos + 1);
                cand[pos] = i;
                count = (count + 1).min(GLOBAL_CANDIDATES);
            }
        }
        let mut best: Option<(f64, f64, Local)> = None;
        for &i in &cand[..count] {
            let si = buf[i].s;
            let (mut lo, mut hi) = (si - self.spacing, si + self.spacing);
            if !self.closed {
                lo = lo.max(self.s_min);
                hi = hi.min(self.s_max);
            }
            let (mut s, mut l) = self.newton_bracketed(p, t, lo, hi, si);
            let mut d2 = (l.r - p).norm_squared();
            if d2.is_nan() || d2 > buf[i].d2 {
                s = si;
                l = self.local(s, t);
                d2 = buf[i].d2;
            }
            if best.is_none_or(|(b, _, _)| d2 < b) {
                best = Some((d2, s, l));
            }
        }
        match best {
            Some((_, s, l)) => self.complete(s, t, &l),
            // Every distance is NaN (p or the curve is not finite): nothing to minimise.
            None => self.eval(self.s_min, t),
        }
    }

    /// Newton on `g = (r - p).r'` inside `[lo, hi]` (unwrapped `s`, evaluated at the wrapped one),
    /// starting at `s0`. Returns the final `s`, wrapped, and the evaluation there.
    fn newton_bracketed(
        &self,
        p: &Vector3<f64>,
        t: f64,
        mut lo: f64,
        mut hi: f64,
        s0: f64,
    ) -> (f64, Local) {
        let mut s = s0;
        let mut l = self.local(self.wrap(s), t);
        let mut dx_old = hi - lo;
        let mut dx = dx_old;
        for _ in 0..BRACKETED_MAX_ITER {
            let (_, g, h) = l.fgh(p);
            // The distance decreases towards the minimum: shrink the bracket on that side.
            if g > 0.0 {
                hi = s;
            } else if g < 0.0 {
                lo = s;
            } else {
                break; // stationary, or NaN
            }
            let newton = s - g / h;
            let use_newton =
                h > 0.0 && newton > lo && newton < hi && (2.0 * g).abs() <= (dx_old * h).abs();
            let s_new = if use_newton { newton } else { 0.5 * (lo + hi) };
            dx_old = dx;
            dx = s_new - s;
            let tol = self.s_tol(s);
            if dx.abs() <= tol {
                break;
            }
            s = s_new;
            l = self.local(self.wrap(s), t);
            if hi - lo <= tol {
                break;
            }
        }
        (self.wrap(s), l)
    }
}

// ---- tracker -----------------------------------------------------------------------------------

/// Cheap global closest point along a tracked trajectory (the outer loop calls it at 100 Hz).
///
/// # Rule
///
/// Each call runs [`Curve::refine`] from the previous `s*`, then checks against the samples
/// cached at the last global search (the *anchor*: point `p_a`, time `t_a`) that
/// [`Curve::closest_global`] would find the same minimum; if the check fails it runs
/// `closest_global` (bit-identical result) and re-anchors.
///
/// Since the anchor, `p` moved by `|p - p_a|` and every curve point by at most `V (t - t_a)`, so
/// every sampled distance `d_i` changed by at most `sigma = |p - p_a| + V (t - t_a)`. The
/// difference of two neighbouring distances changes much less: its gradient is the difference of
/// two unit vectors, at most `2 c / (d_i + d_j - 2 sigma)` for a chord `c` (Dunkl-Williams), plus
/// how much the chord itself moved, `W (t - t_a)`. Sample `i` can be a sampled local minimum now
/// only if neither neighbour can still be certainly lower; that sets, per sample, the `sigma` at
/// which it becomes a *possible minimum*. `V` and `W` bound `|dr/dt|` and `|d2r/dsdt| x spacing`:
/// 1.5 times their largest values over the samples at nine times spanning the next 0.5 s, cached
/// for 0.25 s (an assumption on how fast the curve's motion changes; exact for the paper's curve,
/// whose `|dr/dt| <= 1 m/s`). The local result is returned when
///
/// 1. the run of possible minima at or next to it (the *zone*) spans at most 24 samples;
/// 2. every possible minimum outside the zone is farther than the local result `d` even in the
///    best case: `(d_i + d_j - 1.25 |r_j - r_i|) / 2 - sigma > d` for the segments next to it (a
///    point of a segment is within its arc length, taken as at most 1.25 chords, of both ends);
/// 3. the zone, sampled now (zone plus one sample each side), has exactly one sampled local
///    minimum, and the local result lies within one sample spacing of it;
///
/// and the anchor is younger than 100 calls and 0.25 s of curve time (`t >= t_a`). Otherwise, and
/// on the first call, after [`reset`], or when the curve's range or sampling differ from the
/// anchor's, the call searches globally. The result is `closest_global`'s, up to the rounding of
/// the Newton iterations. Cost per call: one local search, one comparison per cached sample and a
/// few positions; plus a global search when the anchor expires or the motion since it used up the
/// margin (on the paper's run at 100 Hz: every 25 calls, the age limit).
///
/// # Where the argmin is not unique
///
/// Near focal points (centres of curvature) and self-intersections the distance profile is flat
/// or has two equal minima: the zone grows or condition 2 or 3 fails, the tracker searches
/// globally, and its result jumps to the other branch exactly when `closest_global`'s does, which
/// is the correct global behaviour (the field is discontinuous there anyway).
///
/// Deterministic: the same sequence of calls gives the same bits. One tracker follows one curve;
/// [`reset`] it when the curve changes.
///
/// [`reset`]: ClosestPointTracker::reset
#[derive(Debug, Clone, Default)]
pub struct ClosestPointTracker {
    anchor: Option<Anchor>,
    /// Per sample: the `sigma` from which it may be a sampled local minimum, m.
    threshold: Vec<f64>,
    /// Per sample: lower bound on the distance over the segments next to it at the anchor, m.
    lower: Vec<f64>,
    /// Scratch buffer of the global search.
    scan: Vec<Sample>,
    /// Cached motion bounds.
    motion: Option<MotionBound>,
}

#[derive(Debug, Clone, Copy)]
struct Anchor {
    p: Vector3<f64>,
    t: f64,
    /// Bound on the curve's speed `|dr/dt|`, m/s.
    speed: f64,
    /// The last result.
    s: f64,
    calls: u32,
    /// What identifies the curve the cache belongs to.
    range: (f64, f64),
    samples: usize,
    closed: bool,
}

/// `|dr/dt| <= v` (m/s) and `|d2r/dsdt| spacing <= w` (m/s) for times in `[from, to]`.
#[derive(Debug, Clone, Copy)]
struct MotionBound {
    from: f64,
    to: f64,
    v: f64,
    w: f64,
}

impl ClosestPointTracker {
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the tracked branch: the next call searches globally.
    pub fn reset(&mut self) {
        self.anchor = None;
        self.motion = None;
    }

    /// The global closest point of `curve` to `p` at `t` (see the type's documentation).
    pub fn closest(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> CurvePoint {
        if let Some(local) = self.try_local(curve, p, t) {
            return local;
        }
        self.global(curve, p, t)
    }

    fn try_local(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> Option<CurvePoint> {
        let a = self.anchor.as_mut()?;
        let n = curve.samples;
        let same_curve = a.range == curve.s_range()
            && a.samples == n
            && a.closed == curve.closed
            && self.threshold.len() == n;
        if !same_curve {
            self.motion = None;
            return None;
        }
        let age = t - a.t;
        if a.calls >= TRACK_REFRESH_CALLS || !(0.0..=TRACK_MAX_AGE).contains(&age) {
            return None;
        }
        let local = curve.refine(p, t, a.s);
        let d = (p - local.r).norm();
        let sigma = (p - a.p).norm() + a.speed * age;
        let possible = |i: usize| self.threshold[i] <= sigma;
        // 1. The zone: the run of possible minima at or next to the local result.
        let j = curve.nearest_sample(local.s);
        let seed = [Some(j), curve.prev(j), curve.next(j)]
            .into_iter()
            .flatten()
            .find(|&i| possible(i))?;
        let (mut first, mut last, mut len) = (seed, seed, 1);
        while len < n {
            match curve.prev(first) {
                Some(i) if possible(i) => (first, len) = (i, len + 1),
                _ => break,
            }
        }
        while len < n {
            match curve.next(last) {
                Some(i) if possible(i) => (last, len) = (i, len + 1),
                _ => break,
            }
        }
        if len > TRACK_MAX_ZONE {
            return None;
        }
        let in_zone = |i: usize| (i + n - first) % n < len;
        // 2. No possible minimum outside the zone can beat the local result.
        if (0..n).any(|i| possible(i) && !in_zone(i) && self.lower[i] - sigma <= d) {
            return None;
        }
        // 3. The zone, sampled now, has one sampled local minimum, next to the local result.
        let mut now = [(0usize, f64::NAN); TRACK_MAX_ZONE + 2];
        let mut m = 0;
        let mut push = |i: usize| {
            now[m] = (i, (curve.position(curve.sample_s(i), t) - p).norm_squared());
            m += 1;
        };
        let before = curve.prev(first).filter(|&i| !in_zone(i));
        let after = curve
            .next(last)
            .filter(|&i| !in_zone(i) && Some(i) != before);
        before.into_iter().for_each(&mut push);
        let mut i = first;
        for _ in 0..len {
            push(i);
            i = curve.next(i).unwrap_or(i);
        }
        after.into_iter().for_each(&mut push);
        let now = &now[..m];
        let value = |i: usize| now.iter().find(|x| x.0 == i).map(|x| x.1);
        let mut minima = now.iter().filter(|&&(i, v)| {
            in_zone(i)
                && [curve.prev(i), curve.next(i)]
                    .into_iter()
                    .flatten()
                    .all(|nb| value(nb).is_some_and(|w| v <= w))
        });
        let (k, _) = *minima.next()?;
        if minima.next().is_some() {
            return None;
        }
        let gap = (local.s - curve.sample_s(k)).abs();
        let gap = if curve.closed {
            gap.min(curve.s_max - curve.s_min - gap)
        } else {
            gap
        };
        if gap.is_nan() || gap > curve.spacing * (1.0 + 1e-9) {
            return None;
        }
        a.s = local.s;
        a.calls += 1;
        Some(local)
    }

    fn global(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> CurvePoint {
        curve.scan(p, t, &mut self.scan);
        let best = curve.best_of_scan(p, t, &self.scan);
        let motion = self.motion_bound(curve, t);
        // How much the chord of a segment can grow, and its two ends move apart, by `t_a + 0.5 s`.
        let chord_motion = motion.w * TRACK_MAX_AGE;
        let scan = &self.scan;
        let d = |i: usize| scan[i].d2.sqrt();
        let chord = |i: usize, j: usize| (scan[j].r - scan[i].r).norm();
        self.threshold.clear();
        self.lower.clear();
        for i in 0..scan.len() {
            let mut threshold = 0.0_f64;
            let mut lower = f64::INFINITY;
            for j in [curve.prev(i), curve.next(i)].into_iter().flatten() {
                lower = lower.min(0.5 * (d(i) + d(j) - TRACK_ARC_FACTOR * chord(i, j)));
                // `i` stays certainly above `j` while the change of `d_i - d_j`, at most
                // `sigma min(2, 2 c / (d_i + d_j - 2 sigma)) + chord_motion`, is below it.
                let e = d(i) - d(j) - chord_motion;
                if e > 0.0 {
                    let c = chord(i, j) + chord_motion;
                    let sum = d(i) + d(j);
                    threshold = threshold.max((0.5 * e).max(e * sum / (2.0 * (c + e))));
                } else if e.is_nan() {
                    threshold = f64::INFINITY; // NaN: never trust this sample
                }
            }
            self.threshold.push(threshold);
            self.lower.push(lower);
        }
        self.anchor = Some(Anchor {
            p: *p,
            t,
            speed: motion.v,
            s: best.s,
            calls: 0,
            range: curve.s_range(),
            samples: curve.samples,
            closed: curve.closed,
        });
        best
    }

    /// Motion bounds valid from `t` to `t + TRACK_MAX_AGE`: sampled over the samples at five times
    /// spanning `2 TRACK_MAX_AGE` and cached, so they are recomputed at most every
    /// `TRACK_MAX_AGE` of curve time.
    fn motion_bound(&mut self, curve: &Curve, t: f64) -> MotionBound {
        let still = MotionBound {
            from: f64::NEG_INFINITY,
            to: f64::INFINITY,
            v: 0.0,
            w: 0.0,
        };
        if !curve.moving {
            return still;
        }
        if let Some(m) = self.motion {
            if t >= m.from && t + TRACK_MAX_AGE <= m.to {
                return m;
            }
        }
        let span = 2.0 * TRACK_MAX_AGE;
        let (mut v, mut w) = (0.0_f64, 0.0_f64);
        let along = if curve.motion_varies_along {
            &self.scan[..]
        } else {
            &self.scan[..1]
        };
        for k in 0..=TRACK_MOTION_TIMES {
            let tk = t + span * k as f64 / TRACK_MOTION_TIMES as f64;
            for x in along {
                let ff: [f64; 6] = curve.run(&curve.feed_forward, x.s, tk);
                v = v.max(Vector3::new(ff[0], ff[1], ff[2]).norm());
                w = w.max(Vector3::new(ff[3], ff[4], ff[5]).norm());
            }
        }
        let m = MotionBound {
            from: t,
            to: t + span,
            v: TRACK_SPEED_FACTOR * v,
            w: TRACK_SPEED_FACTOR * w * curve.spacing,
        };
        self.motion = Some(m);
        m
    }
}

// ---- expression check --------------------------------------------------------------------------

/// Any whitespace as a plain space (exmex only skips spaces); character positions are unchanged.
fn normalise_whitespace(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_whitespace() { ' ' } else { c })
        .collect()
}

/// First character of a name, as exmex's `[a-zA-Zα-ωΑ-Ω_]`.
fn is_name_start(c: char) -> bool {
    c.is_ascii_alphabetic() || c == '_' || ('α'..='ω').contains(&c) || ('Α'..='Ω').contains(&c)
}

fn is_name_char(c: char) -> bool {
    is_name_start(c) || c.is_ascii_digit()
}

/// Parse check used by scenario validation: `Ok` if `text` parses and uses no variables other
/// than `s` and `t`. Errors name what is wrong and where: the 1-based character position of an
/// unknown name, stray character or unbalanced bracket, or exmex's message with the offending
/// tokens.
pub fn check_expression(text: &str) -> Result<(), String> {
    let text = normalise_whitespace(text);
    if text.trim().is_empty() {
        return Err("empty expression".into());
    }
    let ops = FloatOpsFactory::<f64>::make();
    let is_op = |name: &str| ops.iter().any(|o| o.repr() == name);
    let symbols: Vec<char> = ops
        .iter()
        .filter_map(|o| {
            let mut cs = o.repr().chars();
            match (cs.next(), cs.next()) {
                (Some(c), None) if !is_name_char(c) => Some(c),
                _ => None,
            }
        })
        .collect();
    let unknown = |name: &str, at: usize| {
        format!("unknown variable `{name}` at character {at}: only `s` and `t` are allowed")
    };
    let chars: Vec<char> = text.chars().collect();
    let mut open: Vec<usize> = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        match chars[i] {
            '(' => open.push(i),
            ')' => {
                if open.pop().is_none() {
                    return Err(format!("unmatched `)` at character {}", i + 1));
                }
            }
            '{' => {
                let Some(len) = chars[i + 1..].iter().position(|&c| c == '}') else {
                    return Err(format!("unclosed `{{` at character {}", i + 1));
                };
                let name: String = chars[i + 1..i + 1 + len].iter().collect();
                if name != "s" && name != "t" {
                    return Err(unknown(&name, i + 1));
                }
                i += len + 1;
            }
            '}' => return Err(format!("unmatched `}}` at character {}", i + 1)),
            c if is_name_start(c) => {
                let start = i;
                while i + 1 < chars.len() && is_name_char(chars[i + 1]) {
                    i += 1;
                }
                let name: String = chars[start..=i].iter().collect();
                if name != "s" && name != "t" && !is_op(&name) {
                    return Err(unknown(&name, start + 1));
                }
            }
            c if c.is_ascii_digit() || c == '.' || c == ',' || c == ' ' => {}
            c if symbols.contains(&c) => {}
            c => return Err(format!("unexpected character `{c}` at character {}", i + 1)),
        }
        i += 1;
    }
    if let Some(&at) = open.last() {
        return Err(format!("unclosed `(` at character {}", at + 1));
    }
    let ex = exmex::parse::<f64>(&text).map_err(|e| format!("cannot parse: {e}"))?;
    if let Some(bad) = ex.var_names().iter().find(|v| *v != "s" && *v != "t") {
        return Err(format!(
            "unknown variable `{bad}`: only `s` and `t` are allowed"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::{PI, TAU};

    fn spec(x: &str, y: &str, z: &str, s_min: f64, s_max: f64, closed: bool) -> CurveSpec {
        CurveSpec {
            x: x.into(),
            y: y.into(),
            z: z.into(),
            s_min,
            s_max,
            closed,
            direction: Direction::Increasing,
            samples: 128,
        }
    }

    fn paper() -> Curve {
        Curve::from_spec(&spec(
            "2*sin(0.5*t) + 0.05*(10*cos(s))^2",
            "10*cos(s)",
            "10*sin(s)",
            0.0,
            TAU,
            true,
        ))
        .unwrap()
    }

    fn ros() -> Curve {
        Curve::from_spec(&spec(
            "5*cos(s)",
            "2*sin(s)",
            "cos(4*s) + 2",
            0.0,
            TAU,
            true,
        ))
        .unwrap()
    }

    fn circle() -> Curve {
        Curve::from_spec(&spec("10*cos(s)", "10*sin(s)", "0", 0.0, TAU, true)).unwrap()
    }

    /// Central differences of `position` (and of `eval`'s `dr_dt`) at (s, t).
    fn numeric(c: &Curve, s: f64, t: f64) -> [Vector3<f64>; 4] {
        let h = 1e-5;
        let ds = (c.position(s + h, t) - c.position(s - h, t)) / (2.0 * h);
        let h2 = 1e-4;
        let dss =
            (c.position(s + h2, t) - 2.0 * c.position(s, t) + c.position(s - h2, t)) / (h2 * h2);
        let dt = (c.position(s, t + h) - c.position(s, t - h)) / (2.0 * h);
        let dst = (c.eval(s + h, t).dr_dt - c.eval(s - h, t).dr_dt) / (2.0 * h);
        [ds, dss, dt, dst]
    }

    fn assert_derivatives_match(c: &Curve) {
        for i in 0..40 {
            let s = -3.0 + 0.37 * i as f64;
            let t = 0.5 * i as f64 - 4.0;
            let p = c.eval(s, t);
            assert_eq!(p.r, c.position(s, t));
            let [ds, dss, dt, dst] = numeric(c, s, t);
            assert!(
                (p.dr_ds - ds).norm() < 1e-7,
                "dr/ds at s={s}: {} vs {ds}",
                p.dr_ds
            );
            assert!((p.d2r_ds2 - dss).norm() < 1e-4, "d2r/ds2 at s={s}");
            assert!((p.dr_dt - dt).norm() < 1e-7, "dr/dt at s={s}, t={t}");
            assert!((p.d2r_dsdt - dst).norm() < 1e-7, "d2r/dsdt at s={s}, t={t}");
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match(&paper());
        assert_derivatives_match(&ros());
        // And the paper curve's closed form.
        let c = paper();
        let (s, t) = (0.7, 3.0);
        let p = c.eval(s, t);
        let expect_r = Vector3::new(
            2.0 * (0.5 * t).sin() + 5.0 * s.cos().powi(2),
            10.0 * s.cos(),
            10.0 * s.sin(),
        );
        assert_relative_eq!(p.r, expect_r, epsilon = 1e-12);
        let expect_ds = Vector3::new(-10.0 * s.cos() * s.sin(), -10.0 * s.sin(), 10.0 * s.cos());
        assert_relative_eq!(p.dr_ds, expect_ds, epsilon = 1e-12);
        let expect_dss = Vector3::new(-10.0 * (2.0 * s).cos(), -10.0 * s.cos(), -10.0 * s.sin());
        assert_relative_eq!(p.d2r_ds2, expect_dss, epsilon = 1e-12);
        assert_relative_eq!(
            p.dr_dt,
            Vector3::new((0.5 * t).cos(), 0.0, 0.0),
            epsilon = 1e-12
        );
        assert_eq!(p.d2r_dsdt, Vector3::zeros());
    }

    #[test]
    fn constant_expressions_and_derivatives_are_stored_as_constants() {
        let c = paper();
        assert!(matches!(c.comps[0].e[DST], Expr::Const(0.0)));
        assert!(matches!(c.comps[1].e[DT], Expr::Const(0.0)));
        assert!(matches!(c.comps[1].e[DST], Expr::Const(0.0)));
        let line = Curve::from_spec(&spec("2*PI*s", "π*s + 1", "2", 0.0, 1.0, false)).unwrap();
        assert!(matches!(line.comps[0].e[DS], Expr::Const(v) if v == TAU));
        assert!(matches!(line.comps[0].e[DSS], Expr::Const(0.0)));
        assert!(matches!(line.comps[1].e[DS], Expr::Const(v) if v == PI));
        assert!(matches!(line.comps[2].e[R], Expr::Const(2.0)));
        assert!(matches!(line.comps[2].e[DS], Expr::Const(0.0)));
        assert!(!line.moving && c.moving);
    }

    #[test]
    fn every_expression_of_the_paper_and_ros_curves_runs_on_a_checked_tape() {
        for c in [paper(), ros()] {
            for comp in &c.comps {
                for e in &comp.e {
                    assert!(matches!(e, Expr::Const(_) | Expr::Tape(_)), "{e:?}");
                }
            }
            // All outputs of the merged plans are tape nodes, and shared: the paper curve's 15
            // outputs need only a few distinct sines and cosines.
            assert!(c.full.outs.iter().all(|o| matches!(o, Out::Node(_))));
        }
        let c = paper();
        let trig = c
            .full
            .nodes
            .iter()
            .filter(|n| matches!(n, Node::Un(Un::Sin | Un::Cos, _)))
            .count();
        assert!(trig <= 4, "{:?}", c.full.nodes);
    }

    #[test]
    fn compiled_tapes_follow_exmex_precedence() {
        // exmex: prefix operators bind to the next operand (-2^2 = 4, sin s^2 = (sin s)^2),
        // `^` is left associative, `/` binds tighter than `*` and `-` tighter than `+`.
        let probes = [0.3, 1.5, -2.2];
        for text in [
            "-2^2",
            "-s^2",
            "2^-1",
            "sin s^2",
            "2^3^2",
            "8/4/2",
            "8/4*2",
            "2-3-4",
            "-sin(s)^2",
            "--s",
            "2*-s",
            "s^-0.5",
            "cos 2*s",
            "1+-2*t",
            "2*3^2*2",
            "2^-s*2",
            "1-2+3-s",
            "6/2/3*4*s",
            "-2^-2^-1",
            "sin -s",
            "abs -s+1",
            "atan2(s, 2)^2 + min(s, t) - max(1, s*t)",
            "exp -1*2",
            "sin(s)*-cos(s)^2",
            "{s}*{t} + e^t - E + τ/TAU + PI/π",
            "s/t*s/t - s - t + s",
            "log10(s^2 + 1) + log2(t^2 + 2) + ln(3) + log(s^2 + 2) + sqrt(t^2) + cbrt(s)",
            "floor(s) + ceil(t) + round(s) + trunc(t) + fract(s) + signum(t)",
            "tan(s) + asin(0.5) + acos(0.2) + atan(s) + sinh(s) + cosh(t) + tanh(s)",
            "asinh(s) + acosh(2 + t^2) + atanh(0.3) + 4. + .5",
        ] {
            let ex = exmex::parse::<f64>(text).unwrap();
            let e = Component::parse("x", text, &probes).unwrap().e[R].clone();
            assert!(matches!(e, Expr::Tape(_) | Expr::Const(_)), "{text}: {e:?}");
            for s in [0.3, 1.5, -2.2, 4.0] {
                for t in [0.0, 1.3, 7.9, -0.4] {
                    let want = Expr::Exmex {
                        ex: Box::new(ex.clone()),
                        args: Args::of(&ex).unwrap(),
                    }
                    .eval(s, t);
                    let got = e.eval(s, t);
                    assert!(
                        got.to_bits() == want.to_bits()
                            || (got.is_nan() && want.is_nan())
                            || (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                        "{text} at s={s}, t={t}: {got} vs exmex {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn variables_are_mapped_for_s_only_t_only_and_constant_expressions() {
        // exmex orders variables alphabetically; each component takes its own subset.
        let c = Curve::from_spec(&spec("t", "3 + s", "s*t^2", -1.0, 2.0, false)).unwrap();
        let p = c.eval(0.5, 4.0);
        assert_eq!(p.r, Vector3::new(4.0, 3.5, 8.0));
        assert_eq!(p.dr_ds, Vector3::new(0.0, 1.0, 16.0));
        assert_eq!(p.dr_dt, Vector3::new(1.0, 0.0, 4.0));
        assert_eq!(p.d2r_dsdt, Vector3::new(0.0, 0.0, 8.0));
        let c = Curve::from_spec(&spec("t*0 + s", "{s}*{t}", "2", 0.0, 1.0, false)).unwrap();
        let p = c.eval(0.25, -2.0);
        assert_eq!(p.r, Vector3::new(0.25, -0.5, 2.0));
        assert_eq!(p.dr_ds, Vector3::new(1.0, -2.0, 0.0));
    }

    #[test]
    fn symbolic_derivatives_of_every_function_match_central_differences() {
        let probes = [0.31, 0.77, 1.4];
        for text in [
            "abs(s - 9) + 3*s*t",
            "signum(s - 9)*s + floor(s) + ceil(t) + round(s) + trunc(t) + fract(3*s)",
            "sin(s*t) + cos(s^2) + tan(0.5*s) + asin(0.3*s) + acos(0.2*t) + atan(s*t)",
            "sinh(s) + cosh(t*s) + tanh(s - t) + asinh(s*t) + acosh(2 + s^2) + atanh(0.4*s)",
            "exp(-s*t) + sqrt(1 + s^2) + cbrt(2 + s) + ln(2 + s) + log(3 + t) + log2(s + 1)",
            "log10(s + 2)*t + s^t + 2^s + (1 + s)^-1.5 + s^3*t^4 + (s + t)^0.5",
            "atan2(s, t + 2) + min(s, 2*t) + max(s^2, t) + e^(s*t) + PI*s/(1 + t^2)",
            "-s^2 + --t + -(s*t)",
        ] {
            let c = Component::parse("x", text, &probes).unwrap();
            for (k, e) in c.e.iter().enumerate() {
                assert!(
                    !e.is_finite_difference(),
                    "{text}: derivative {k} fell back to {e:?}"
                );
            }
            for (s, t) in [(0.45, 0.7), (1.1, -0.3), (0.2, 2.5)] {
                let h = 1e-6;
                let f = |s: f64, t: f64| c.e[R].eval(s, t);
                let ds = (f(s + h, t) - f(s - h, t)) / (2.0 * h);
                let dt = (f(s, t + h) - f(s, t - h)) / (2.0 * h);
                let dss = (c.e[DS].eval(s + h, t) - c.e[DS].eval(s - h, t)) / (2.0 * h);
                let dst = (c.e[DT].eval(s + h, t) - c.e[DT].eval(s - h, t)) / (2.0 * h);
                for (k, want) in [(DS, ds), (DSS, dss), (DT, dt), (DST, dst)] {
                    let got = c.e[k].eval(s, t);
                    assert!(
                        (got - want).abs() <= 1e-6 * (1.0 + want.abs()),
                        "{text}: derivative {k} at ({s}, {t}): {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn components_the_compiler_cannot_read_fall_back_to_exmex_and_central_differences() {
        // exmex also reads binary functions infix (`s max -9`); the compiler does not.
        let c = Curve::from_spec(&spec(
            "(s max -9) + 3*s*t",
            "10*cos(s)",
            "s",
            0.0,
            5.0,
            false,
        ))
        .unwrap();
        assert!(matches!(c.comps[0].e[R], Expr::Exmex { .. }));
        assert!(c.comps[0].e[1..].iter().all(Expr::is_finite_difference));
        assert!(matches!(c.comps[1].e[DS], Expr::Tape(_)));
        assert!(matches!(c.comps[2].e[DS], Expr::Const(1.0)));
        for i in 0..20 {
            let (s, t) = (0.2 + 0.23 * i as f64, 0.3 * i as f64 - 2.0);
            let p = c.eval(s, t);
            assert_eq!(p.r[0], s + 3.0 * s * t);
            assert_relative_eq!(
                p.dr_ds[0],
                1.0 + 3.0 * t,
                epsilon = 1e-8,
                max_relative = 1e-9
            );
            assert!(p.d2r_ds2[0].abs() < 1e-6, "{}", p.d2r_ds2[0]);
            assert_relative_eq!(p.dr_dt[0], 3.0 * s, epsilon = 1e-8, max_relative = 1e-9);
            assert_relative_eq!(p.d2r_dsdt[0], 3.0, epsilon = 1e-6);
            assert_eq!(p.dr_ds[1], -10.0 * s.sin());
        }
    }

    fn wrapped_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    }

    #[test]
    fn closest_point_on_circle_matches_radial_projection() {
        let c = circle();
        let points = [
            Vector3::new(30.0, 40.0, 5.0),   // far
            Vector3::new(-18.0, -9.0, 3.0),  // about 20 m from the origin, 10 from the curve
            Vector3::new(-25.0, 12.0, -6.0), // about 20 m from the curve
            Vector3::new(10.1, 0.05, 0.0),   // near
            Vector3::new(0.0, -9.99, 0.01),  // near, at s = 3 pi / 2
            Vector3::new(1.0, 0.001, 0.0),   // near the centre (focal point)
            Vector3::new(-9.9, -1e-9, 0.0),  // near the seam at s = pi
            Vector3::new(9.9, -1e-9, 0.0),   // just below the wrap point s = 0
        ];
        for p in points {
            let cp = c.closest_global(&p, 0.0);
            let s_exact = p.y.atan2(p.x).rem_euclid(TAU);
            let r_exact = 10.0 * Vector3::new(p.x, p.y, 0.0).normalize();
            assert!(
                wrapped_diff(cp.s, s_exact) < 1e-12,
                "{p}: {} vs {s_exact}",
                cp.s
            );
            assert!((cp.r - r_exact).norm() < 1e-10, "{p}");
            assert!((0.0..TAU).contains(&cp.s));
            assert_eq!(cp, c.eval(cp.s, 0.0));
        }
    }

    #[test]
    fn closest_point_on_open_line_matches_projection_and_clamps_at_the_ends() {
        // r(s) = a + s u, s in [-1, 2].
        let c = Curve::from_spec(&spec("1 + s", "2*s", "3 - 0.5*s", -1.0, 2.0, false)).unwrap();
        let a = Vector3::new(1.0, 0.0, 3.0);
        let u = Vector3::new(1.0, 2.0, -0.5);
        for p in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2.0, 1.0, 7.0),
            Vector3::new(-30.0, 5.0, 1.0),
            Vector3::new(50.0, 60.0, 0.0),   // beyond s_max
            Vector3::new(-10.0, -40.0, 0.0), // beyond s_min
            Vector3::new(1.5, 1.0, 2.75),    // on the line
        ] {
            let s_free: f64 = (p - a).dot(&u) / u.norm_squared();
            let s_exact = s_free.clamp(-1.0, 2.0);
            for cp in [c.closest_global(&p, 0.0), c.refine(&p, 0.0, 0.3)] {
                assert!((cp.s - s_exact).abs() < 1e-12, "{p}: {} vs {s_exact}", cp.s);
                assert!((cp.r - (a + s_exact * u)).norm() < 1e-12);
            }
        }
        // Clamped exactly at the ends.
        assert_eq!(c.closest_global(&Vector3::new(50.0, 60.0, 0.0), 0.0).s, 2.0);
        assert_eq!(
            c.closest_global(&Vector3::new(-10.0, -40.0, 0.0), 0.0).s,
            -1.0
        );
        assert_eq!(c.refine(&Vector3::new(-10.0, -40.0, 0.0), 0.0, 1.9).s, -1.0);
    }

    /// Brute force over `n` uniform samples: (s, distance).
    fn dense(c: &Curve, p: &Vector3<f64>, t: f64, n: usize) -> (f64, f64) {
        let (lo, hi) = c.s_range();
        (0..n)
            .map(|k| {
                let s = lo + (hi - lo) * k as f64 / n as f64;
                (s, (p - c.position(s, t)).norm())
            })
            .fold((0.0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b })
    }

    #[test]
    fn closest_point_from_far_start_on_paper_curve_agrees_with_dense_sampling() {
        let c = paper();
        let cases = [
            (Vector3::new(20.0, -10.0, 5.0), 0.0), // the paper's p(0)
            (Vector3::new(20.0, -10.0, 5.0), 7.3),
            (Vector3::new(-15.0, 22.0, -30.0), 1.0),
            (Vector3::new(3.0, 0.5, -0.2), 2.0), // inside the loop, near the focal region
            (Vector3::new(0.0, 0.0, 12.0), 4.0),
            (Vector3::new(60.0, 1.0, 1.0), 0.5),
        ];
        for (p, t) in cases {
            let cp = c.closest_global(&p, t);
            let d = (p - cp.r).norm();
            let (s_b, d_b) = dense(&c, &p, t, 100_000);
            assert!(d <= d_b + 1e-12, "{p} t={t}: {d} > brute {d_b}");
            assert!(d >= d_b - 1e-6, "{p} t={t}");
            assert!(
                wrapped_diff(cp.s, s_b) < 2e-4,
                "{p} t={t}: s {} vs {s_b}",
                cp.s
            );
            // A stationary point: (r - p).r' = 0.
            assert!((cp.r - p).dot(&cp.dr_ds).abs() < 1e-9 * (1.0 + d));
        }
        let c = ros();
        for (p, t) in [
            (Vector3::new(4.0, -3.0, 0.0), 0.0),
            (Vector3::new(0.0, 0.0, 2.5), 0.0),
            (Vector3::new(-9.0, 6.0, 8.0), 0.0),
        ] {
            let cp = c.closest_global(&p, t);
            let (_, d_b) = dense(&c, &p, t, 100_000);
            let d = (p - cp.r).norm();
            assert!(d <= d_b + 1e-12 && d >= d_b - 1e-6, "{p}: {d} vs {d_b}");
        }
    }

    #[test]
    fn refine_converges_to_machine_precision_from_a_close_start() {
        let c = paper();
        let p = Vector3::new(1.0, 8.0, 7.0);
        let t = 1.5;
        let exact = c.closest_global(&p, t);
        for ds in [0.2, -0.1, 1e-3, 0.0] {
            let cp = c.refine(&p, t, exact.s + ds);
            assert!(
                wrapped_diff(cp.s, exact.s) < 1e-14,
                "from {ds}: {} vs {}",
                cp.s,
                exact.s
            );
            assert!((cp.r - p).dot(&cp.dr_ds).abs() < 1e-12);
        }
    }

    #[test]
    fn refine_wraps_on_closed_and_clamps_on_open_curves() {
        let c = circle();
        // Closest point at s = 0.05; start on the other side of the seam.
        let p = Vector3::new(12.0 * 0.05_f64.cos(), 12.0 * 0.05_f64.sin(), 0.0);
        let cp = c.refine(&p, 0.0, TAU - 0.1);
        assert!((cp.s - 0.05).abs() < 1e-13, "{}", cp.s);
        let cp = c.refine(&Vector3::new(12.0, -0.6, 0.0), 0.0, 0.1);
        assert!((0.0..TAU).contains(&cp.s) && (cp.s - (TAU - 0.05_f64.atan())).abs() < 1e-12);
        // Outside the range s0 is wrapped / clamped first.
        assert!((c.refine(&p, 0.0, 0.05 + 3.0 * TAU).s - 0.05).abs() < 1e-13);
        let line = Curve::from_spec(&spec("s", "0", "0", 0.0, 1.0, false)).unwrap();
        assert_eq!(line.refine(&Vector3::new(5.0, 1.0, 0.0), 0.0, 7.0).s, 1.0);
        assert_eq!(line.refine(&Vector3::new(5.0, 1.0, 0.0), 0.0, 0.2).s, 1.0);
        assert_eq!(line.refine(&Vector3::new(-5.0, 1.0, 0.0), 0.0, 0.7).s, 0.0);
    }

    fn agree(c: &Curve, tracked: &CurvePoint, p: &Vector3<f64>, t: f64) {
        let global = c.closest_global(p, t);
        let (dt, dg) = ((p - tracked.r).norm(), (p - global.r).norm());
        assert!(
            (dt - dg).abs() <= 1e-9 * (1.0 + dg),
            "t={t} p={p}: tracked {} d={dt}, global {} d={dg}",
            tracked.s,
            global.s
        );
    }

    #[test]
    fn tracker_along_trajectories_always_agrees_with_closest_global() {
        // A vehicle converging to the moving paper curve from the paper's start, steered by a
        // simple field (eq. 13 without feed-forward), then a fast orbit of the ROS curve with a
        // wobbling offset.
        let c = paper();
        let mut tracker = ClosestPointTracker::new();
        let mut p = Vector3::new(20.0, -10.0, 5.0);
        let dt = 0.01;
        let mut locals = 0;
        for k in 0..6000 {
            let t = k as f64 * dt;
            let cp = tracker.closest(&c, &p, t);
            agree(&c, &cp, &p, t);
            if tracker.anchor.is_some_and(|a| a.calls > 0) {
                locals += 1;
            }
            let d = p - cp.r;
            let g = 2.0 / PI * (15.0 * d.norm()).atan();
            let h = (1.0 - g * g).sqrt();
            let v = 2.0 * (-g * d / d.norm().max(1e-12) + h * cp.dr_ds.normalize());
            p += v * dt;
        }
        assert!(
            locals > 5000,
            "the tracker should mostly stay local, {locals}"
        );

        let c = ros();
        let mut tracker = ClosestPointTracker::new();
        for k in 0..4000 {
            let t = k as f64 * 0.01;
            let s = 0.9 * t;
            let off = 0.8 * (1.3 * t).sin();
            let p = c.position(s, t) + Vector3::new(off, 0.5 * off, 0.3 * (0.7 * t).cos());
            let cp = tracker.closest(&c, &p, t);
            agree(&c, &cp, &p, t);
        }
    }

    #[test]
    fn tracker_jumps_branches_with_closest_global_where_the_argmin_is_not_unique() {
        // Across the major axis of an ellipse, inside its evolute: two symmetric closest points
        // at s = +-1.075; and through (next to) the centre of a circle.
        let ellipse = Curve::from_spec(&spec("5*cos(s)", "2*sin(s)", "0", 0.0, TAU, true)).unwrap();
        let line = |k: usize| Vector3::new(2.0, -1.0 + 0.005 * k as f64 + 0.0025, 0.0);
        let across_centre = |k: usize| Vector3::new(14.9625 - 0.075 * k as f64, 1e-3, 0.0);
        for (c, path) in [
            (ellipse, &line as &dyn Fn(usize) -> Vector3<f64>),
            (circle(), &across_centre),
        ] {
            let mut tracker = ClosestPointTracker::new();
            let mut jumps = 0;
            let mut last_s = None;
            for k in 0..400 {
                let p = path(k);
                let cp = tracker.closest(&c, &p, 0.0);
                agree(&c, &cp, &p, 0.0);
                if let Some(s0) = last_s {
                    jumps += usize::from(wrapped_diff(cp.s, s0) > 1.0);
                }
                last_s = Some(cp.s);
            }
            assert_eq!(jumps, 1);
        }
    }

    #[test]
    fn tracker_is_deterministic_and_reset_restarts_globally() {
        let c = paper();
        let run = || {
            let mut tr = ClosestPointTracker::new();
            (0..500)
                .map(|k| {
                    let t = 0.01 * k as f64;
                    let p = Vector3::new(3.0 * t.sin(), 11.0 * (0.3 * t).cos(), 4.0 + t);
                    let cp = tr.closest(&c, &p, t);
                    (cp.s.to_bits(), cp.r.map(f64::to_bits))
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        let mut tr = ClosestPointTracker::new();
        let p = Vector3::new(0.0, 10.5, 0.0);
        tr.closest(&c, &p, 0.0);
        tr.reset();
        // After a reset the result is the global search, bit for bit.
        let q = Vector3::new(0.0, -10.5, 0.2);
        assert_eq!(tr.closest(&c, &q, 0.1), c.closest_global(&q, 0.1));
    }

    #[test]
    fn direction_sign_follows_the_direction() {
        let mut sp = spec("10*cos(s)", "10*sin(s)", "0", 0.0, TAU, true);
        assert_eq!(Curve::from_spec(&sp).unwrap().direction_sign(), 1.0);
        sp.direction = Direction::Decreasing;
        let c = Curve::from_spec(&sp).unwrap();
        assert_eq!(c.direction_sign(), -1.0);
        assert!(c.is_closed());
        assert_eq!(c.s_range(), (0.0, TAU));
    }

    #[test]
    fn check_expression_names_unknown_variables_and_parse_errors() {
        let e = check_expression("10*cos(q)").unwrap_err();
        assert!(e.contains("`q`") && e.contains("character 8"), "{e}");
        let e = check_expression("10*cos(s").unwrap_err();
        assert!(
            e.contains("unclosed `(`") && e.contains("character 7"),
            "{e}"
        );
        let e = check_expression("10*cos(s))").unwrap_err();
        assert!(
            e.contains("unmatched `)`") && e.contains("character 10"),
            "{e}"
        );
        let e = check_expression("{x} + s").unwrap_err();
        assert!(e.contains("`x`"), "{e}");
        let e = check_expression("2 # s").unwrap_err();
        assert!(e.contains("`#`") && e.contains("character 3"), "{e}");
        let e = check_expression("s *").unwrap_err();
        assert!(e.contains("operator"), "{e}");
        assert!(check_expression("  ").is_err());
        for ok in [
            "2*PI*s",
            "π*s",
            "TAU*t",
            "2",
            "t",
            "s^0.5 + sqrt(s) + abs(t) + exp(ln(2)) + tan(s)",
            "atan2(s, t) + min(s, 1)",
            "10*cos(s)\n + 2",
        ] {
            assert_eq!(check_expression(ok), Ok(()), "{ok}");
        }
    }

    #[test]
    fn from_spec_errors_name_the_component_the_expression_and_the_problem() {
        let e = Curve::from_spec(&spec("s", "10*cos(q)", "0", 0.0, 1.0, false)).unwrap_err();
        assert!(
            e.contains("curve y") && e.contains("10*cos(q)") && e.contains("`q`"),
            "{e}"
        );
        let e = Curve::from_spec(&spec("s", "0", "10*sin(s", 0.0, 1.0, false)).unwrap_err();
        assert!(
            e.contains("curve z") && e.contains("10*sin(s") && e.contains("unclosed"),
            "{e}"
        );
        let e = Curve::from_spec(&spec("sqrt(s)", "0", "0", -1.0, 1.0, false)).unwrap_err();
        assert!(e.contains("curve x") && e.contains("NaN"), "{e}");
        let e = Curve::from_spec(&spec("s", "1/s", "0", 0.0, 1.0, false)).unwrap_err();
        assert!(e.contains("curve y") && e.contains("inf"), "{e}");
    }

    #[test]
    fn from_spec_rejects_bad_ranges_points_and_closed_curves_that_do_not_close() {
        assert!(Curve::from_spec(&spec("s", "0", "0", 1.0, 1.0, false)).is_err());
        assert!(Curve::from_spec(&spec("s", "0", "0", 0.0, f64::NAN, false)).is_err());
        let mut sp = spec("s", "0", "0", 0.0, 1.0, false);
        sp.samples = 2;
        assert!(Curve::from_spec(&sp).is_err());
        let e = Curve::from_spec(&spec("1", "2", "3", 0.0, 1.0, false)).unwrap_err();
        assert!(e.contains("point"), "{e}");
        let e = Curve::from_spec(&spec("10*cos(s)", "10*sin(s)", "0", 0.0, 6.2, true)).unwrap_err();
        assert!(e.contains("closed"), "{e}");
    }

    #[test]
    fn polyline_spans_the_range() {
        let c = circle();
        let pts = c.polyline(0.0, 5);
        assert_eq!(pts.len(), 5);
        assert_relative_eq!(pts[0], Vector3::new(10.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(pts[2], Vector3::new(-10.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(pts[4], pts[0], epsilon = 1e-12);
        assert!(c.polyline(0.0, 0).is_empty());
        assert_eq!(c.polyline(0.0, 1).len(), 1);
    }

    #[test]
    fn non_finite_inputs_do_not_panic() {
        let c = paper();
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        let _ = c.closest_global(&nan, 0.0);
        let _ = c.refine(&nan, 0.0, 1.0);
        let _ = c.refine(&Vector3::zeros(), f64::NAN, f64::NAN);
        let mut tr = ClosestPointTracker::new();
        let _ = tr.closest(&c, &nan, 0.0);
        let _ = tr.closest(&c, &Vector3::new(1.0, 2.0, 3.0), f64::INFINITY);
        let inf = Vector3::repeat(f64::INFINITY);
        let _ = tr.closest(&c, &inf, 1.0);
    }

    #[test]
    fn tracker_agrees_on_open_rotating_and_self_intersecting_curves() {
        let dt = 0.01;
        // An open parabola, the point running past both ends.
        let parabola = Curve::from_spec(&spec("s", "0.2*s^2", "0", -5.0, 5.0, false)).unwrap();
        // A circle rotating in its plane and bobbing (d2r/dsdt != 0).
        let rotating = Curve::from_spec(&spec(
            "10*cos(s + 0.3*t)",
            "10*sin(s + 0.3*t)",
            "sin(t)",
            0.0,
            TAU,
            true,
        ))
        .unwrap();
        // A figure eight, crossing itself at the origin.
        let eight =
            Curve::from_spec(&spec("10*sin(s)", "5*sin(2*s)", "0", 0.0, TAU, true)).unwrap();
        type Path = fn(f64) -> Vector3<f64>;
        let cases: [(Curve, Path); 3] = [
            (parabola, |t| {
                Vector3::new(-8.0 + 0.4 * t, 2.0 + (0.7 * t).sin(), 0.5)
            }),
            (rotating, |t| {
                Vector3::new(9.0 * (0.5 * t).cos(), 9.0 * (0.5 * t).sin(), 0.3 * t.cos())
            }),
            (eight, |t| {
                Vector3::new(10.0 * (0.4 * t).sin(), 5.0 * (0.8 * t).sin() + 0.3, 0.2)
            }),
        ];
        for (c, path) in cases {
            let mut tracker = ClosestPointTracker::new();
            for k in 0..4000 {
                let t = k as f64 * dt;
                let p = path(t);
                let cp = tracker.closest(&c, &p, t);
                agree(&c, &cp, &p, t);
            }
        }
    }

    #[test]
    fn random_text_never_panics() {
        let tokens = [
            "s", "t", "(", ")", "+", "-", "*", "/", "^", "sin", "cos", "abs", "atan2", ",", "2",
            "0.5", ".", "{", "}", "PI", "π", "e", " ", "q", "sqrt", "ln", "min", "é", "{s}", "\n",
            "1e-3", "#", "τ",
        ];
        let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for _ in 0..3000 {
            let n = (next() % 9) as usize + 1;
            let text: String = (0..n)
                .map(|_| tokens[(next() % tokens.len() as u64) as usize])
                .collect();
            let _ = check_expression(&text);
            if let Ok(c) = Curve::from_spec(&spec(&text, "s", "0", 0.0, 1.0, false)) {
                let _ = c.closest_global(&Vector3::new(0.3, 0.2, 0.1), 0.5);
            }
        }
    }

    #[test]
    fn deeply_nested_expressions_do_not_exhaust_the_stack() {
        for depth in [150, 1000] {
            let text = format!("{}s{}", "(".repeat(depth), ")".repeat(depth));
            let c = Curve::from_spec(&spec(&text, "2*s", "0", 0.0, 1.0, false)).unwrap();
            assert_eq!(c.eval(0.5, 0.0).dr_ds, Vector3::new(1.0, 2.0, 0.0));
            let sum = vec!["sin(s)"; 2000].join(" + ");
            let c = Curve::from_spec(&spec(&sum, "s", "0", 0.0, 1.0, false)).unwrap();
            assert_relative_eq!(
                c.eval(0.5, 0.0).d2r_ds2[0],
                -2000.0 * 0.5_f64.sin(),
                max_relative = 1e-9
            );
        }
    }

    /// `cargo test -p igc-shared --release --lib curve::tests::bench -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn bench_eval_position_and_closest_point() {
        use std::hint::black_box;
        use std::time::Instant;
        let c = paper();
        let n = 2_000_000;
        let time = |name: &str, n: usize, f: &mut dyn FnMut(usize)| {
            let start = Instant::now();
            for i in 0..n {
                f(i);
            }
            let ns = start.elapsed().as_nanos() as f64 / n as f64;
            println!("{name}: {ns:.1} ns/call");
        };
        let mut acc = 0.0;
        time("position (paper curve)", n, &mut |i| {
            acc += black_box(c.position(black_box(i as f64 * 1e-6), 0.3)).x;
        });
        time("eval (paper curve)", n, &mut |i| {
            acc += black_box(c.eval(black_box(i as f64 * 1e-6), 0.3)).dr_ds.x;
        });
        time("closest_global (paper curve)", 20_000, &mut |i| {
            let p = Vector3::new(20.0, -10.0 + 1e-3 * i as f64, 5.0);
            acc += black_box(c.closest_global(&p, 0.3)).s;
        });
        let mut tr = ClosestPointTracker::new();
        let mut p = Vector3::new(20.0, -10.0, 5.0);
        let mut per_call = Vec::with_capacity(60_000);
        for k in 0..60_000 {
            let t = (k % 6000) as f64 * 0.01;
            if k % 6000 == 0 {
                p = Vector3::new(20.0, -10.0, 5.0);
                tr.reset();
            }
            let start = Instant::now();
            let cp = tr.closest(&c, black_box(&p), t);
            per_call.push(start.elapsed().as_nanos() as f64);
            let d = p - cp.r;
            let g = 2.0 / PI * (15.0 * d.norm()).atan();
            let h = (1.0 - g * g).sqrt();
            p += 0.02 * (-g * d / d.norm().max(1e-12) + h * cp.dr_ds.normalize());
        }
        let mean = per_call.iter().sum::<f64>() / per_call.len() as f64;
        per_call.sort_by(f64::total_cmp);
        println!(
            "tracked closest (paper run, 100 Hz): mean {mean:.0} ns, median {:.0} ns, 99% {:.0} ns, \
             max {:.0} ns",
            per_call[per_call.len() / 2],
            per_call[per_call.len() * 99 / 100],
            per_call[per_call.len() - 1]
        );
        let s0 = c.closest_global(&Vector3::new(0.0, 10.2, 0.1), 0.0).s;
        time("refine from a warm start", 200_000, &mut |i| {
            let p = Vector3::new(0.0, 10.2, 0.1 + 1e-7 * (i % 100) as f64);
            acc += black_box(c.refine(&p, 0.0, s0)).s;
        });
        println!("{acc}");
    }
}
