//! The expression compiler: each component of a curve, exmex text in `s` and `t`, checked and
//! compiled into tapes for its value and four derivatives (see the syntax in the curve's
//! documentation).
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

use std::collections::HashMap;
use std::fmt;

use exmex::prelude::*;
use exmex::{FloatOpsFactory, MakeOperators, MatchLiteral};

/// exmex's expression type with [`DecimalLiteral`] numbers.
type FlatExpr = FlatEx<f64, FloatOpsFactory<f64>, DecimalLiteral>;

/// Number literals as exmex writes them (`2`, `0.5`, `.5`, `5.`), and with a decimal exponent
/// (`1e9`, `2.5E-3`, `1e+6`), which exmex's own matcher reads as a number followed by the name
/// `e9`.
#[derive(Clone, Debug)]
struct DecimalLiteral;

impl MatchLiteral for DecimalLiteral {
    fn is_literal(text: &str) -> Option<&str> {
        number_prefix(text)
    }
}

/// The number literal at the start of `text`, if one is there (see [`number_len`]).
fn number_prefix(text: &str) -> Option<&str> {
    let bytes = text.as_bytes();
    number_len(|i| bytes.get(i).map(|&b| char::from(b))).map(|n| &text[..n])
}

/// Length of the number literal whose characters `at(0), at(1), ...` gives: digits with at most
/// one `.` (a lone `.` is none), then an optional exponent `e`/`E`, an optional sign and at
/// least one digit (without the digit, the `e` is not part of the number). Every character of a
/// number is ASCII, so the length is in bytes and in characters alike.
fn number_len(at: impl Fn(usize) -> Option<char>) -> Option<usize> {
    let digits_from = |start: usize| {
        (start..)
            .take_while(|&i| at(i).is_some_and(|c| c.is_ascii_digit()))
            .count()
    };
    let mut mantissa = 0;
    let mut dots = 0;
    while let Some(c) = at(mantissa).filter(|c| c.is_ascii_digit() || *c == '.') {
        dots += usize::from(c == '.');
        mantissa += 1;
    }
    if dots > 1 || mantissa == dots {
        return None;
    }
    if !matches!(at(mantissa), Some('e' | 'E')) {
        return Some(mantissa);
    }
    let sign = usize::from(matches!(at(mantissa + 1), Some('+' | '-')));
    match digits_from(mantissa + 1 + sign) {
        0 => Some(mantissa),
        n => Some(mantissa + 1 + sign + n),
    }
}

/// Parses `text` with exmex (and [`DecimalLiteral`] numbers).
fn exmex_parse(text: &str) -> exmex::ExResult<FlatExpr> {
    FlatExpr::parse(text)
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
            let (start, chars) = (self.pos, &self.chars);
            let len = number_len(|i| chars.get(start + i).copied())?;
            self.pos += len;
            let number: String = self.chars[start..self.pos].iter().collect();
            return Some(self.b.num(number.parse().ok()?));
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

/// One instruction of a compiled plan: a node with its operator and constant operands resolved
/// when the plan is built, so that evaluating it is one dispatch (a node is an operator inside
/// a node kind, and reads a constant from the buffer). Each computes what its node does, the
/// same operation on the same operands in the same order: the same bits.
#[derive(Debug, Clone, Copy)]
enum Op {
    Num(f64),
    S,
    T,
    Add(u32, u32),
    Sub(u32, u32),
    Mul(u32, u32),
    Div(u32, u32),
    /// `c + v`, `v + c`, ... for a constant `c`.
    KAdd(f64, u32),
    AddK(u32, f64),
    KSub(f64, u32),
    SubK(u32, f64),
    KMul(f64, u32),
    MulK(u32, f64),
    KDiv(f64, u32),
    DivK(u32, f64),
    Neg(u32),
    Sin(u32),
    Cos(u32),
    /// The sine of the operand into the instruction's slot and its cosine into the second slot:
    /// one libm `sincos` for a node pair `sin(a)`, `cos(a)` (the bits of `sin` and `cos` alone).
    SinCos(u32, u32),
    Un(Un, u32),
    Bin(Bin, u32, u32),
    Powi(i32, u32),
}

/// An [`Op`] and the buffer slot (its node's index) it writes.
#[derive(Debug, Clone, Copy)]
struct Instr {
    dst: u32,
    op: Op,
}

impl Instr {
    /// Node `i` of `nodes` as an instruction.
    fn compile(nodes: &[Node], i: usize) -> Instr {
        let constant = |a: u32| match nodes[a as usize] {
            Node::Num(c) => Some(c),
            _ => None,
        };
        let op = match nodes[i] {
            Node::Num(c) => Op::Num(c),
            Node::S => Op::S,
            Node::T => Op::T,
            Node::Un(Un::Neg, a) => Op::Neg(a),
            Node::Un(Un::Sin, a) => Op::Sin(a),
            Node::Un(Un::Cos, a) => Op::Cos(a),
            Node::Un(op, a) => Op::Un(op, a),
            Node::Powi(n, a) => Op::Powi(n, a),
            Node::Bin(op, a, b) => match (op, constant(a), constant(b)) {
                (Bin::Add, Some(c), None) => Op::KAdd(c, b),
                (Bin::Add, None, Some(c)) => Op::AddK(a, c),
                (Bin::Add, _, _) => Op::Add(a, b),
                (Bin::Sub, Some(c), None) => Op::KSub(c, b),
                (Bin::Sub, None, Some(c)) => Op::SubK(a, c),
                (Bin::Sub, _, _) => Op::Sub(a, b),
                (Bin::Mul, Some(c), None) => Op::KMul(c, b),
                (Bin::Mul, None, Some(c)) => Op::MulK(a, c),
                (Bin::Mul, _, _) => Op::Mul(a, b),
                (Bin::Div, Some(c), None) => Op::KDiv(c, b),
                (Bin::Div, None, Some(c)) => Op::DivK(a, c),
                (Bin::Div, _, _) => Op::Div(a, b),
                _ => Op::Bin(op, a, b),
            },
        };
        Instr { dst: i as u32, op }
    }

    /// The slots it writes: its own, and a [`Op::SinCos`]'s cosine.
    fn writes(&self) -> impl Iterator<Item = u32> {
        let cos = match self.op {
            Op::SinCos(_, cos) => Some(cos),
            _ => None,
        };
        std::iter::once(self.dst).chain(cos)
    }
}

/// The nodes `kept` of `nodes` (in order) as instructions, each pair `sin(a)`, `cos(a)` of
/// them fused into one [`Op::SinCos`] at the first of the two: `a` comes before both, and every
/// reader of either after both.
fn compile_program(nodes: &[Node], kept: &[usize]) -> Vec<Instr> {
    let trig_of = |i: usize, want: Un| -> Option<u32> {
        let Node::Un(op, a) = nodes[i] else {
            return None;
        };
        (op == want).then_some(a)
    };
    let partner = |i: usize| -> Option<usize> {
        let (a, other) = match nodes[i] {
            Node::Un(Un::Sin, a) => (a, Un::Cos),
            Node::Un(Un::Cos, a) => (a, Un::Sin),
            _ => return None,
        };
        kept.iter().copied().find(|&j| trig_of(j, other) == Some(a))
    };
    let mut program = Vec::with_capacity(kept.len());
    for &i in kept {
        match partner(i) {
            Some(j) if j < i => {} // fused into `j`'s instruction
            Some(j) => {
                let (sin, cos, a) = match nodes[i] {
                    Node::Un(Un::Sin, a) => (i, j, a),
                    Node::Un(_, a) => (j, i, a),
                    _ => unreachable!("a partner is a sine or a cosine"),
                };
                program.push(Instr {
                    dst: sin as u32,
                    op: Op::SinCos(a, cos as u32),
                });
            }
            None => program.push(Instr::compile(nodes, i)),
        }
    }
    program
}

/// A plan's buffer of values, one slot per node.
trait Slots {
    fn get(&self, i: u32) -> f64;
    fn set(&mut self, i: u32, x: f64);
}

/// A stack buffer: `N` is a power of two at least the plan's node count, so reducing a slot
/// modulo `N` changes no slot and lets the compiler drop the bounds checks.
impl<const N: usize> Slots for [f64; N] {
    #[inline(always)]
    fn get(&self, i: u32) -> f64 {
        self[i as usize % N]
    }
    #[inline(always)]
    fn set(&mut self, i: u32, x: f64) {
        self[i as usize % N] = x;
    }
}

/// A heap buffer (plans of over 512 nodes).
impl Slots for [f64] {
    #[inline(always)]
    fn get(&self, i: u32) -> f64 {
        self[i as usize]
    }
    #[inline(always)]
    fn set(&mut self, i: u32, x: f64) {
        self[i as usize] = x;
    }
}

/// Runs the instructions in order at `(s, t)`, each writing its slot of `v` (a buffer of
/// [`with_slots`]).
#[inline]
fn exec(program: &[Instr], s: f64, t: f64, v: &mut [f64]) {
    macro_rules! on_stack {
        ($($n:literal),*) => {$(
            if let Ok(a) = <&mut [f64; $n]>::try_from(&mut *v) {
                return exec_on(program, s, t, a);
            }
        )*};
    }
    on_stack!(16, 32, 64, 128, 512);
    exec_on(program, s, t, v)
}

#[inline(always)]
fn exec_on<V: Slots + ?Sized>(program: &[Instr], s: f64, t: f64, v: &mut V) {
    for ins in program {
        let x = match ins.op {
            Op::Num(c) => c,
            Op::S => s,
            Op::T => t,
            Op::Add(a, b) => v.get(a) + v.get(b),
            Op::Sub(a, b) => v.get(a) - v.get(b),
            Op::Mul(a, b) => v.get(a) * v.get(b),
            Op::Div(a, b) => v.get(a) / v.get(b),
            Op::KAdd(c, b) => c + v.get(b),
            Op::AddK(a, c) => v.get(a) + c,
            Op::KSub(c, b) => c - v.get(b),
            Op::SubK(a, c) => v.get(a) - c,
            Op::KMul(c, b) => c * v.get(b),
            Op::MulK(a, c) => v.get(a) * c,
            Op::KDiv(c, b) => c / v.get(b),
            Op::DivK(a, c) => v.get(a) / c,
            Op::Neg(a) => -v.get(a),
            Op::Sin(a) => v.get(a).sin(),
            Op::Cos(a) => v.get(a).cos(),
            Op::SinCos(a, cos) => {
                let (sin, c) = v.get(a).sin_cos();
                v.set(cos, c);
                sin
            }
            Op::Un(op, a) => op.apply(v.get(a)),
            Op::Bin(op, a, b) => op.apply(v.get(a), v.get(b)),
            Op::Powi(n, a) => v.get(a).powi(n),
        };
        v.set(ins.dst, x);
    }
}

/// A zeroed buffer for a plan of `n` nodes: on the stack up to 512, a power of two long
/// (what [`exec`] runs without bounds checks), else on the heap.
#[inline]
fn with_slots<R>(n: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    macro_rules! on_stack {
        ($n:expr) => {{
            let mut v = [0.0; $n];
            f(&mut v[..])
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

/// A zeroed buffer of `n` values, on the stack up to 512 ([`with_slots`]' buffer, cut to `n`).
#[inline]
fn with_buffer<R>(n: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    with_slots(n, |v| f(&mut v[..n]))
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
    fn of(ex: &FlatExpr) -> Option<Args> {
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
    Exmex { ex: Box<FlatExpr>, args: Args },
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

/// Indices of a component's expressions: `r`, `dr/ds`, `d2r/ds2`, `dr/dt`, `d2r/dsdt`,
/// `d2r/dt2`.
pub(super) const R: usize = 0;
pub(super) const DS: usize = 1;
pub(super) const DSS: usize = 2;
pub(super) const DT: usize = 3;
pub(super) const DST: usize = 4;
pub(super) const DTT: usize = 5;

/// One coordinate of `r(s, t)`: `r`, `dr/ds`, `d2r/ds2`, `dr/dt`, `d2r/dsdt`, `d2r/dt2`.
#[derive(Clone, Debug)]
pub(super) struct Component {
    /// The expression as checked (whitespace as spaces), for errors.
    pub(super) text: String,
    /// Indexed by [`R`], [`DS`], [`DSS`], [`DT`], [`DST`], [`DTT`].
    e: [Expr; 6],
}

impl Component {
    /// Checks and compiles one component. At `probe_s` x `PROBE_T` the compiled value is checked
    /// against exmex and each derivative against a central difference of the expression one
    /// order lower.
    pub(super) fn parse(name: &str, text: &str, probe_s: &[f64]) -> Result<Component, String> {
        let text = normalise_whitespace(text);
        let fail = |what: String| format!("curve {name} = `{text}`: {what}");
        check_expression(&text).map_err(fail)?;
        let ex = exmex_parse(&text).map_err(|e| fail(format!("cannot parse: {e}")))?;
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
            let dtt = dt.finite_difference(Var::T);
            [reference.clone(), ds, dss, dt, dst, dtt]
        });
        for (k, lower, wrt) in [
            (DS, R, Var::S),
            (DSS, DS, Var::S),
            (DT, R, Var::T),
            (DST, DT, Var::S),
            (DTT, DT, Var::T),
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

    /// The value and its five derivatives as unchecked tapes; `None` if this parser does not
    /// read `text` (exmex accepts a little more, such as infix `s min 2`).
    fn compile(text: &str) -> Option<[Expr; 6]> {
        let mut b = Builder::default();
        let r = parse_into(&mut b, text)?;
        let ds = b.derivative(r, Var::S);
        let dss = b.derivative(ds, Var::S);
        let dt = b.derivative(r, Var::T);
        let dst = b.derivative(dt, Var::S);
        let dtt = b.derivative(dt, Var::T);
        let labels = [
            "",
            "d/ds of ",
            "d2/ds2 of ",
            "d/dt of ",
            "d2/dsdt of ",
            "d2/dt2 of ",
        ];
        let mut out = [r, ds, dss, dt, dst, dtt]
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

    /// The value and the five derivatives at `(s, t)`, each evaluated alone.
    pub(super) fn eval_each(&self, s: f64, t: f64) -> [f64; 6] {
        self.e.each_ref().map(|e| e.eval(s, t))
    }

    /// Whether `dr/dt` is anything but the constant 0: the curve moves.
    pub(super) fn moves(&self) -> bool {
        !matches!(self.e[DT], Expr::Const(v) if v == 0.0)
    }

    /// Whether `dr/dt` or `d2r/dsdt` depend on `s` (if not, one sample describes the motion).
    pub(super) fn motion_varies_along_s(&self) -> bool {
        self.e[DT..=DST].iter().any(|e| match e {
            Expr::Const(_) => false,
            Expr::Tape(tape) => tape.nodes.contains(&Node::S),
            _ => true,
        })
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
pub(super) struct Plan {
    nodes: Vec<Node>,
    outs: Vec<Out>,
    /// The nodes that do not depend on `s`, compiled: evaluated once for a fixed `t`
    /// ([`Plan::at_time`]).
    fixed_s: Vec<Instr>,
    /// The nodes that depend on `s`, compiled: all a scan along `s` at fixed `t` re-evaluates.
    along_s: Vec<Instr>,
    /// Of them, those that depend on `s` only (their values at given `s` can be kept,
    /// [`SampleCache`]) ...
    s_only: Vec<Instr>,
    /// ... and those that depend on `s` and `t`.
    s_and_t: Vec<Instr>,
}

/// The values of a plan's nodes that depend on `s` only, at a fixed list of `s` (a curve's
/// samples): computed once, they are the bits each evaluation there would compute again.
#[derive(Clone, Debug, Default)]
pub(super) struct SampleCache {
    /// The slots held, in the plan's buffer.
    slots: Vec<u32>,
    /// `slots.len()` values per point, point after point.
    values: Vec<f64>,
}

/// A plan fixed at one time `t`: the nodes that do not depend on `s` hold their values at `t`,
/// so each [`PlanAt::run`] evaluates only the nodes that depend on `s`. The same operations on
/// the same operands as [`Plan::run`] at `(s, t)`: the same bits.
pub(super) struct PlanAt<'a> {
    plan: &'a Plan,
    comps: &'a [Component; 3],
    t: f64,
    v: &'a mut [f64],
}

impl PlanAt<'_> {
    /// The plan's outputs at `(s, t)`.
    #[inline]
    pub(super) fn run<const K: usize>(&mut self, s: f64) -> [f64; K] {
        exec(&self.plan.along_s, s, self.t, self.v);
        let mut out = [0.0; K];
        self.plan.outputs(self.comps, s, self.t, self.v, &mut out);
        out
    }

    /// The plan's outputs at point `i` of `cache` (made by [`Plan::sample_cache`] of this plan),
    /// which is at `s`: the nodes that depend on `s` only are taken from it.
    #[inline]
    pub(super) fn run_cached<const K: usize>(
        &mut self,
        cache: &SampleCache,
        i: usize,
        s: f64,
    ) -> [f64; K] {
        let m = cache.slots.len();
        for (&k, &x) in cache.slots.iter().zip(&cache.values[i * m..(i + 1) * m]) {
            self.v[k as usize] = x;
        }
        exec(&self.plan.s_and_t, s, self.t, self.v);
        let mut out = [0.0; K];
        self.plan.outputs(self.comps, s, self.t, self.v, &mut out);
        out
    }
}

#[derive(Clone, Copy, Debug)]
enum Out {
    Node(u32),
    /// `(component, derivative)`
    Expr(u8, u8),
}

impl Plan {
    pub(super) fn new(comps: &[Component; 3], which: &[(usize, usize)]) -> Plan {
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
        // Which of `s` and `t` each node depends on.
        let mut depends: Vec<(bool, bool)> = Vec::with_capacity(nodes.len());
        for node in &nodes {
            let d = match *node {
                Node::S => (true, false),
                Node::T => (false, true),
                Node::Num(_) => (false, false),
                Node::Un(_, a) | Node::Powi(_, a) => depends[a as usize],
                Node::Bin(_, a, b) => {
                    let (da, db) = (depends[a as usize], depends[b as usize]);
                    (da.0 || db.0, da.1 || db.1)
                }
            };
            depends.push(d);
        }
        let program = |keep: &dyn Fn((bool, bool)) -> bool| -> Vec<Instr> {
            let kept: Vec<usize> = (0..nodes.len()).filter(|&i| keep(depends[i])).collect();
            compile_program(&nodes, &kept)
        };
        Plan {
            fixed_s: program(&|(on_s, _)| !on_s),
            along_s: program(&|(on_s, _)| on_s),
            s_only: program(&|(on_s, on_t)| on_s && !on_t),
            s_and_t: program(&|(on_s, on_t)| on_s && on_t),
            nodes,
            outs,
        }
    }

    /// The values of the nodes that depend on `s` only at each point of `along`.
    pub(super) fn sample_cache(&self, along: impl Iterator<Item = f64>) -> SampleCache {
        let slots: Vec<u32> = self.s_only.iter().flat_map(Instr::writes).collect();
        let mut values = Vec::new();
        with_slots(self.nodes.len(), |v| {
            // The nodes they read that do not depend on `s` are constants: any `t` gives them.
            exec(&self.fixed_s, f64::NAN, 0.0, v);
            for s in along {
                exec(&self.s_only, s, f64::NAN, v);
                values.extend(slots.iter().map(|&k| v[k as usize]));
            }
        });
        SampleCache { slots, values }
    }

    /// Runs `f` with the plan fixed at `t` ([`PlanAt`]): its nodes that do not depend on `s`
    /// evaluated once.
    #[inline]
    pub(super) fn at_time<R>(
        &self,
        comps: &[Component; 3],
        t: f64,
        f: impl FnOnce(PlanAt<'_>) -> R,
    ) -> R {
        with_slots(self.nodes.len(), |v| {
            // These never read `s`.
            exec(&self.fixed_s, f64::NAN, t, v);
            f(PlanAt {
                plan: self,
                comps,
                t,
                v,
            })
        })
    }

    /// Runs the plan at `(s, t)`: its merged tape, then any output that is not part of it
    /// (evaluated alone, from `comps`).
    #[inline]
    pub(super) fn run<const K: usize>(&self, comps: &[Component; 3], s: f64, t: f64) -> [f64; K] {
        let mut out = [0.0; K];
        with_slots(self.nodes.len(), |v| {
            // Each node reads earlier nodes only, and those that do not depend on `s` read none
            // that do: both orders give every node the same operands.
            exec(&self.fixed_s, s, t, v);
            exec(&self.along_s, s, t, v);
            self.outputs(comps, s, t, v, &mut out)
        });
        out
    }

    /// [`Plan::run`] by the nodes interpreted one by one, in order: the reference the compiled
    /// programs are checked against.
    #[cfg(test)]
    fn run_interpreted<const K: usize>(&self, comps: &[Component; 3], s: f64, t: f64) -> [f64; K] {
        let mut out = [0.0; K];
        with_values(&self.nodes, s, t, |v| {
            self.outputs(comps, s, t, v, &mut out)
        });
        out
    }

    /// The outputs from the tape's values `v` at `(s, t)`.
    #[inline]
    fn outputs(&self, comps: &[Component; 3], s: f64, t: f64, v: &[f64], out: &mut [f64]) {
        for (o, slot) in self.outs.iter().zip(out.iter_mut()) {
            *slot = match *o {
                Out::Node(i) => v[i as usize],
                Out::Expr(c, k) => comps[c as usize].e[k as usize].eval(s, t),
            };
        }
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
            c if c.is_ascii_digit() || c == '.' => {
                // A number, with its exponent (`1e9`: not the name `e9`); the rest is exmex's.
                if let Some(len) = number_len(|k| chars.get(i + k).copied()) {
                    i += len - 1;
                }
            }
            ',' | ' ' => {}
            c if symbols.contains(&c) => {}
            c => return Err(format!("unexpected character `{c}` at character {}", i + 1)),
        }
        i += 1;
    }
    if let Some(&at) = open.last() {
        return Err(format!("unclosed `(` at character {}", at + 1));
    }
    let ex = exmex_parse(&text).map_err(|e| format!("cannot parse: {e}"))?;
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
    use crate::curve::tests::{paper, ros, spec};
    use crate::curve::Curve;
    use approx::assert_relative_eq;
    use nalgebra::Vector3;
    use std::f64::consts::{PI, TAU};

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

    /// Every plan of curves using every kind of instruction (constants left and right of each
    /// operator, a fallback function, `powi`), compiled, gives the bits of its nodes interpreted
    /// one by one, alone, fixed at a time and from the samples' cache.
    #[test]
    fn compiled_plans_and_cached_samples_give_the_bits_of_the_interpreted_nodes() {
        let mixed = Curve::from_spec(&spec(
            "2/(1 + s^2) - 3 - s/4 + (2 - s)*t + atan2(s, 2) + abs(s - t) + s^3 + 1/(t + 9)",
            "exp(-s)*sin(t) + 3 - t/2 + cos(s*t) + s*s/(t + 5) + t - s",
            "sqrt(3 + s) + max(s, t) - 2*-s + tanh(s)^2*t + 0.5*cos(0.5*s)",
            -2.0,
            3.0,
            false,
        ))
        .unwrap();
        let same = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
        };
        for c in [paper(), ros(), mixed] {
            let kinds = c.full.along_s.iter().chain(&c.full.fixed_s);
            let konst = kinds.filter(|i| {
                matches!(
                    i.op,
                    Op::KAdd(..)
                        | Op::AddK(..)
                        | Op::KSub(..)
                        | Op::SubK(..)
                        | Op::KMul(..)
                        | Op::MulK(..)
                        | Op::KDiv(..)
                        | Op::DivK(..)
                )
            });
            assert!(konst.count() >= 3);
            let samples: Vec<f64> = (0..c.samples).map(|i| c.sample_s(i)).collect();
            for t in [0.0, 0.137, 3.3, -71.0] {
                for plan in [&c.pos, &c.local, &c.feed_forward, &c.full] {
                    let cache = plan.sample_cache(samples.iter().copied());
                    plan.at_time(&c.comps, t, |mut at| {
                        for (i, &s) in samples.iter().enumerate() {
                            let want: [f64; 15] = plan.run_interpreted(&c.comps, s, t);
                            let alone: [f64; 15] = plan.run(&c.comps, s, t);
                            // Cached first: the buffer still holds the last point's values.
                            let cached: [f64; 15] = at.run_cached(&cache, i, s);
                            let fixed: [f64; 15] = at.run(s);
                            for got in [alone, fixed, cached] {
                                assert!(same(&got, &want), "s={s} t={t}: {got:?} vs {want:?}");
                            }
                        }
                    });
                }
            }
        }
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
            let ex = exmex_parse(text).unwrap();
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
                let dtt = (c.e[DT].eval(s, t + h) - c.e[DT].eval(s, t - h)) / (2.0 * h);
                for (k, want) in [(DS, ds), (DSS, dss), (DT, dt), (DST, dst), (DTT, dtt)] {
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
    fn numbers_take_a_decimal_exponent() {
        assert_eq!(number_prefix("1e9*s"), Some("1e9"));
        assert_eq!(number_prefix("2.5E-3)"), Some("2.5E-3"));
        assert_eq!(number_prefix("1e+6"), Some("1e+6"));
        assert_eq!(number_prefix(".5e1"), Some(".5e1"));
        // Without a digit after it, `e` is not part of the number.
        assert_eq!(number_prefix("2e"), Some("2"));
        assert_eq!(number_prefix("2e-s"), Some("2"));
        assert_eq!(number_prefix("3*e"), Some("3"));
        assert_eq!(number_prefix("."), None);
        assert_eq!(number_prefix("1.2.3"), None);
        assert_eq!(number_prefix("e5"), None);
        // Found trying the stack: `s^1e9` was `unknown variable e9`.
        for ok in ["s^1e9", "1e-3*s", "2.5E+1 + t", "1e0*cos(s)", "s*1E2"] {
            assert_eq!(check_expression(ok), Ok(()), "{ok}");
        }
        assert!(check_expression("2e").is_err());
        let c =
            Curve::from_spec(&spec("1e-3*s + 2.5E+1", "s*1E2", "1e0", 0.0, 1.0, false)).unwrap();
        let p = c.eval(0.5, 0.0);
        assert_relative_eq!(p.r, Vector3::new(25.0005, 50.0, 1.0), max_relative = 1e-12);
        assert_relative_eq!(p.dr_ds, Vector3::new(1e-3, 100.0, 0.0), max_relative = 1e-9);
        // exmex (the reference the tapes are checked against) reads them alike.
        let ex = exmex_parse("2.5e-1*s").unwrap();
        assert_eq!(ex.eval(&[2.0]).unwrap(), 0.5);
        // A value too large for the range is a curve error, no longer a parse error.
        let e = Curve::from_spec(&spec("s^1e9", "s", "0", 0.0, 2.0, false)).unwrap_err();
        assert!(!e.contains("unknown variable"), "{e}");
    }

    #[test]
    fn random_text_never_panics() {
        let tokens = [
            "s", "t", "(", ")", "+", "-", "*", "/", "^", "sin", "cos", "abs", "atan2", ",", "2",
            "0.5", ".", "{", "}", "PI", "π", "e", " ", "q", "sqrt", "ln", "min", "é", "{s}", "\n",
            "1e-3", "#", "τ", "2E+", "e9",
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
}
