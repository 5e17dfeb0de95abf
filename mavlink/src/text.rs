//! `STATUSTEXT` as a ground station shows it: 50 bytes, ASCII, numbers in `%g`-style shortest
//! notation (`1e-30`, `1e-05`, `0.0001`, `1e+06`), and a text that does not fit is said in
//! fewer words, never cut through a number.

/// `STATUSTEXT.text` holds this many bytes.
pub const STATUSTEXT_BYTES: usize = 50;

/// `x` as C's `%g` would choose the notation (exponent below 1e-4 and from 1e6 on, unless
/// the digits need more), with the fewest digits that read back as `x`. A value that is a
/// float32 (every value a ground station sends or reads) gets float32's digits: `3.2`, not
/// `3.200000047683716`.
pub fn g(x: f64) -> String {
    if x.is_nan() {
        return "NaN".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "inf" } else { "-inf" }.into();
    }
    if x == 0.0 {
        return if x.is_sign_negative() { "-0" } else { "0" }.into();
    }
    let as_f32 = x as f32;
    let (sci, fixed) = if as_f32 as f64 == x {
        (format!("{as_f32:e}"), format!("{as_f32}"))
    } else {
        (format!("{x:e}"), format!("{x}"))
    };
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    let digits = mantissa.chars().filter(|c| c.is_ascii_digit()).count() as i32;
    if exp < -4 || exp >= digits.max(6) {
        let sign = if exp < 0 { '-' } else { '+' };
        format!("{mantissa}e{sign}{:02}", exp.abs())
    } else {
        fixed
    }
}

/// `text` with every number in it written by [`g`] (a rule's message prints Rust's notation).
pub fn numbers_g(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        let core = word.trim_end_matches([',', ':', ')', ']', ';']);
        let tail = &word[core.len()..];
        let lead = core.len() - core.trim_start_matches(['(', '[', '±']).len();
        let (open, number) = core.split_at(lead);
        // Only what reads as a number and looks like one (not a word such as `inf` inside a
        // key, nor `e5`).
        let numeric = number.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '+')
            || matches!(number, "NaN" | "inf");
        match number.parse::<f64>() {
            Ok(x) if numeric => {
                out.push_str(open);
                out.push_str(&g(x));
                out.push_str(tail);
            }
            _ => out.push_str(word),
        }
        word.clear();
    };
    for c in text.chars() {
        if c == ' ' {
            flush(&mut word, &mut out);
            out.push(' ');
        } else {
            word.push(c);
        }
    }
    flush(&mut word, &mut out);
    out
}

/// `text` in ASCII: `±` spelled `+-`, any other character outside ASCII `?`.
pub fn ascii(text: &str) -> String {
    text.replace('±', "+-")
        .chars()
        .map(|c| if c.is_ascii() { c } else { '?' })
        .collect()
}

/// Fewer words for the same rule, tried in order until the text fits.
const SHORTER: [(&str, &str); 11] = [
    (" and finite", ""),
    ("must be positive", "must be > 0"),
    ("must be non-negative", "must be >= 0"),
    ("must be at most", "at most"),
    ("must be ", ""),
    (" violated", ""),
    (", got ", ": "),
    (" < ", "<"),
    (" refused:", ":"),
    ("(within ", "("),
    ("finite ", ""),
];

/// The first of `texts` (in ASCII) that fits [`STATUSTEXT_BYTES`]; else the last, said in
/// fewer words (`SHORTER`) until it fits; else `fallback` (which the caller keeps short).
pub fn fit(texts: &[String], fallback: &str) -> String {
    let texts: Vec<String> = texts.iter().map(|t| ascii(t)).collect();
    if let Some(t) = texts.iter().find(|t| t.len() <= STATUSTEXT_BYTES) {
        return t.clone();
    }
    let mut t = texts.last().cloned().unwrap_or_default();
    for (long, short) in SHORTER {
        t = t.replace(long, short);
        if t.len() <= STATUSTEXT_BYTES {
            return t;
        }
    }
    let f = ascii(fallback);
    // The fallback is a name and a number (<= 16 + 30 bytes); cut only what follows them.
    f.chars().take(STATUSTEXT_BYTES).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_in_g_notation_with_the_fewest_digits() {
        for (x, s) in [
            (1e-30, "1e-30"),
            (0.00001, "1e-05"),
            (0.0001, "0.0001"),
            (1e6, "1e+06"),
            (100000.0, "100000"),
            (1234567.0, "1234567"),
            (3.2f32 as f64, "3.2"),
            (0.1, "0.1"),
            (-2.5, "-2.5"),
            (1e9, "1e+09"),
            (f64::NAN, "NaN"),
            (f64::NEG_INFINITY, "-inf"),
            (f32::from_bits(6) as f64, "8e-45"),
            (f32::MAX as f64, "3.4028235e+38"),
            (0.0, "0"),
        ] {
            assert_eq!(g(x), s, "{x:e}");
        }
    }

    #[test]
    fn numbers_inside_a_message_are_rewritten_and_words_kept() {
        assert_eq!(
            numbers_g("must be finite (within ±1e9), got 0.00001"),
            "must be finite (within ±1e+09), got 1e-05"
        );
        assert_eq!(
            numbers_g("lambda < d_in < d_in0 violated: 0.5 < 1e-30 < 4"),
            "lambda < d_in < d_in0 violated: 0.5 < 1e-30 < 4"
        );
        assert_eq!(numbers_g("k_g_obstacle: inf"), "k_g_obstacle: inf");
    }

    #[test]
    fn a_long_text_is_said_in_fewer_words_never_cut() {
        let long = "jacobian_step_t refused: must be positive and finite, got -1e-30".to_string();
        let t = fit(std::slice::from_ref(&long), "x");
        assert!(t.len() <= STATUSTEXT_BYTES, "{t}");
        assert!(t.ends_with("-1e-30"), "{t}");
        assert_eq!(fit(&["± a".into()], "x"), "+- a");
    }
}
