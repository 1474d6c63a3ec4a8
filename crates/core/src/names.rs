//! Suggestions for misspelt names: the nearest known key of a configuration, by edit distance.

/// The Levenshtein distance between two strings (in characters).
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        cur[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// The known name nearest to `name`, if one is close enough to be a likely misspelling (at most
/// a third of its length, and at least one edit, away).
///
/// ```
/// let known = ["scaling_factor", "huber_delta", "normal_delta"];
/// assert_eq!(nestdex_core::nearest("scalling_factor", &known), Some("scaling_factor"));
/// assert_eq!(nestdex_core::nearest("colour", &known), None);
/// ```
pub fn nearest<'a>(name: &str, known: &[&'a str]) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(1);
    known
        .iter()
        .map(|k| (edit_distance(name, k), *k))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
}

/// Adds "did you mean …?" to a serde error about an unknown field ("unknown field `x`,
/// expected one of `a`, `b`" or "… expected `a`"), naming the nearest expected field; other
/// messages are returned unchanged.
///
/// ```
/// let m = "unknown field `checkpint`, expected one of `name`, `description`, `checkpoint`";
/// assert!(nestdex_core::suggest_field(m).ends_with("(did you mean `checkpoint`?)"));
/// ```
pub fn suggest_field(message: &str) -> String {
    let Some(start) = message.find("unknown field `") else {
        return message.to_string();
    };
    let rest = &message[start + "unknown field `".len()..];
    let Some(end) = rest.find('`') else {
        return message.to_string();
    };
    let field = &rest[..end];
    let Some(exp) = rest.find("expected") else {
        return message.to_string();
    };
    // "expected one of `a`, `b`, `c`" / "expected `a` or `b`": the backticked names up to the
    // first text that is not a separator.
    let mut list = rest[exp + "expected".len()..].trim_start();
    list = list.strip_prefix("one of").unwrap_or(list).trim_start();
    let mut known = Vec::new();
    while let Some(after) = list.strip_prefix('`') {
        let Some(close) = after.find('`') else {
            break;
        };
        known.push(&after[..close]);
        let tail = &after[close + 1..];
        match [", ", " or ", ", or "]
            .iter()
            .find_map(|sep| tail.strip_prefix(sep))
        {
            Some(next) => list = next,
            None => break,
        }
    }
    match nearest(field, &known) {
        Some(k) => format!("{message} (did you mean `{k}`?)"),
        None => message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_are_levenshtein() {
        assert_eq!(edit_distance("", ""), 0);
        assert_eq!(edit_distance("abc", ""), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("scalling_factor", "scaling_factor"), 1);
        assert_eq!(edit_distance("flaw", "lawn"), 2);
    }

    #[test]
    fn suggestions_need_a_close_name() {
        let known = ["huber_delta", "normal_delta", "low_pass_alpha"];
        assert_eq!(nearest("huber_detla", &known), Some("huber_delta"));
        assert_eq!(nearest("lowpass_alpha", &known), Some("low_pass_alpha"));
        assert_eq!(nearest("x", &known), None);
        let m = "unknown field `x`, expected `name`";
        assert_eq!(suggest_field(m), m);
        // The list ends where the separators do (a parser may quote the input after it).
        let m = "unknown field `chekpoint`, expected `name` or `checkpoint` at | chekpoint: `chekpoint`";
        assert!(suggest_field(m).ends_with("(did you mean `checkpoint`?)"));
        assert_eq!(suggest_field("other error"), "other error");
    }
}
