//! Numbers as the pages and figures show them: rounded to what they mean, at most six
//! significant digits.

/// `x` with at most `n` significant digits, trailing zeros dropped: `sig(0.1 + 0.2, 6)` is
/// `0.3`, `sig(1234.5678, 4)` is `1235`, `sig(2.5e-7, 6)` is `2.5e-7`.
pub fn sig(x: f64, n: usize) -> String {
    if !x.is_finite() {
        return x.to_string();
    }
    let n = n.max(1);
    let trim = |t: &str| {
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_owned()
        } else {
            t.to_owned()
        }
    };
    // The exponent after rounding to `n` digits (999.9996 is 1.00000e3), so that the fixed
    // form below has exactly `n` significant digits.
    let e = format!("{x:.0$e}", n - 1);
    let (mantissa, exp) = e.split_once('e').unwrap_or((&e, "0"));
    let exp: i32 = exp.parse().unwrap_or(0);
    if (-4..n as i32).contains(&exp) {
        let decimals = (n as i32 - 1 - exp).max(0) as usize;
        trim(&format!("{x:.decimals$}"))
    } else {
        format!("{}e{exp}", trim(mantissa))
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
    let mut s = out;
    // `Some(v)` to `v`, with its own closing parenthesis.
    while let Some(open) = s.find("Some(") {
        let inner = open + "Some(".len();
        let mut depth = 1;
        let Some(close) = s[inner..].find(|c| {
            depth += match c {
                '(' => 1,
                ')' => -1,
                _ => 0,
            };
            depth == 0
        }) else {
            break;
        };
        s = format!(
            "{}{}{}",
            &s[..open],
            &s[inner..inner + close],
            &s[inner + close + 1..]
        );
    }
    // `Name { a: 1, b: 2 }` to `(a: 1, b: 2)`, the innermost first.
    while let Some(open) = s.rfind(" { ") {
        let Some(close) = s[open..].find(" }").map(|k| k + open) else {
            break;
        };
        let name_start = s[..open]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |k| k + 1);
        s = format!(
            "{}({}){}",
            &s[..name_start],
            &s[open + 3..close],
            &s[close + 2..]
        );
    }
    if s == "None" {
        return "off".into();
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
        assert_eq!(sig(999999.7, 6), "1e6");
        assert_eq!(sig(0.0, 6), "0");
        assert_eq!(sig(123456789.0, 6), "1.23457e8");
        assert_eq!(sig(30.0, 6), "30");
        assert_eq!(sig(f64::NAN, 6), "NaN");
    }
}
