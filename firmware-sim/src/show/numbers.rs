//! Numbers as the pages and figures show them: rounded to what they mean, at most six
//! significant digits.

/// `x` with at most `n` significant digits, trailing zeros dropped: `sig(0.1 + 0.2, 6)` is
/// `0.3`, `sig(1234.5678, 4)` is `1235`, `sig(2.5e-7, 6)` is `2.5e-7`.
pub fn sig(x: f64, n: usize) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    if x == 0.0 {
        return "0".into();
    }
    let n = n.max(1);
    let mag = x.abs().log10().floor() as i32;
    let trim = |t: String| {
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            t
        }
    };
    if (-4..n as i32).contains(&mag) {
        let decimals = (n as i32 - 1 - mag).max(0) as usize;
        let t = trim(format!("{x:.decimals$}"));
        // Rounding may carry into one more digit (999.9996 to 1000.000): count again.
        let digits = t.chars().filter(char::is_ascii_digit).count();
        let lead = t.trim_start_matches(['-', '0', '.']).len();
        if lead <= n || digits <= n {
            return t;
        }
        return trim(format!("{x:.0$}", decimals.saturating_sub(1)));
    }
    let e = format!("{x:.0$e}", n - 1);
    match e.split_once('e') {
        Some((m, exp)) => format!("{}e{exp}", trim(m.to_owned())),
        None => e,
    }
}

/// `text` with every decimal number in it ([`sig`]) to at most six significant digits, and
/// `Some(..)` wrappers and struct names of a Debug text dropped, so that a setting reads as
/// `k: 0.06, yaw: 1` rather than `Options { k: Some(0.060000002), .. }`.
pub fn rounded(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        let c = b[i] as char;
        let starts = c.is_ascii_digit()
            && (i == 0 || !(b[i - 1] as char).is_ascii_alphanumeric() && b[i - 1] != b'_');
        if starts {
            let mut j = i;
            while j < b.len()
                && ((b[j] as char).is_ascii_digit()
                    || b[j] == b'.'
                    || ((b[j] == b'e' || b[j] == b'E') && j + 1 < b.len())
                    || ((b[j] == b'-' || b[j] == b'+') && j > i && matches!(b[j - 1], b'e' | b'E')))
            {
                j += 1;
            }
            let token = &text[i..j];
            match token.parse::<f64>() {
                Ok(v) if token.contains(['.', 'e', 'E']) => out.push_str(&sig(v, 6)),
                _ => out.push_str(token),
            }
            i = j;
        } else {
            out.push(c);
            i += 1;
        }
    }
    let mut s = out.replace("Some(", "(").replace("(None)", "none");
    // `Name { a: 1, b: 2 }` to `a: 1, b: 2`.
    while let Some(open) = s.find(" { ") {
        let name_start = s[..open]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |k| k + 1);
        let Some(close) = s[open..].find(" }").map(|k| k + open) else {
            break;
        };
        let inner = s[open + 3..close].to_owned();
        s = format!("{}({inner}){}", &s[..name_start], &s[close + 2..]);
    }
    // A single value in parentheses (what was `Some(v)`) reads as the value.
    let mut from = 0;
    while let Some(open) = s[from..].find('(').map(|k| k + from) {
        match s[open + 1..]
            .find(['(', ')', ',', ':'])
            .map(|k| k + open + 1)
        {
            Some(close) if s.as_bytes()[close] == b')' => {
                s = format!("{}{}{}", &s[..open], &s[open + 1..close], &s[close + 1..]);
            }
            _ => from = open + 1,
        }
    }
    s.replace(": None", ": off")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_at_most_six_significant_digits() {
        assert_eq!(sig(0.1 + 0.2, 6), "0.3");
        assert_eq!(sig(1234.5678, 4), "1235");
        assert_eq!(sig(2.5e-7, 6), "2.5e-7");
        assert_eq!(sig(-0.0156125, 3), "-0.0156");
        assert_eq!(sig(999.9996, 6), "1000");
        assert_eq!(sig(123456789.0, 6), "1.23457e8");
        assert_eq!(sig(30.0, 6), "30");
        assert_eq!(sig(f64::NAN, 6), "NaN");
    }
}
