//! A small XML element tree (read with `quick-xml`) for editing MJCF documents before MuJoCo
//! compiles them: elements, attributes in order, child elements; comments and text are dropped
//! (MJCF carries none that matters).

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};

use crate::error::{Error, Result};

/// An XML element.
#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    /// Tag name.
    pub name: String,
    /// Attributes, in document order.
    pub attrs: Vec<(String, String)>,
    /// Child elements.
    pub children: Vec<Element>,
}

impl Element {
    /// An element without attributes or children.
    pub fn new(name: &str) -> Self {
        Element {
            name: name.to_string(),
            attrs: Vec::new(),
            children: Vec::new(),
        }
    }

    /// The element with attribute `key` set to `value` (builder style).
    pub fn with(mut self, key: &str, value: impl Into<String>) -> Self {
        self.set(key, value);
        self
    }

    /// Attribute `key`'s value.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Sets attribute `key` (replacing its value, or appending it).
    pub fn set(&mut self, key: &str, value: impl Into<String>) {
        let value = value.into();
        match self.attrs.iter_mut().find(|(k, _)| k == key) {
            Some((_, v)) => *v = value,
            None => self.attrs.push((key.to_string(), value)),
        }
    }

    /// The first child named `name`.
    pub fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    /// The first child named `name`, created at the end if there is none.
    pub fn child_mut_or_insert(&mut self, name: &str) -> &mut Element {
        let i = match self.children.iter().position(|c| c.name == name) {
            Some(i) => i,
            None => {
                self.children.push(Element::new(name));
                self.children.len() - 1
            }
        };
        &mut self.children[i]
    }

    /// Visits this element and every descendant, depth first.
    pub fn walk<'a>(&'a self, f: &mut impl FnMut(&'a Element)) {
        f(self);
        for c in &self.children {
            c.walk(f);
        }
    }

    /// Writes the element as XML (two-space indentation).
    pub fn write(&self, out: &mut String, depth: usize) {
        for _ in 0..depth {
            out.push_str("  ");
        }
        out.push('<');
        out.push_str(&self.name);
        for (k, v) in &self.attrs {
            out.push(' ');
            out.push_str(k);
            out.push_str("=\"");
            out.push_str(&escape(v));
            out.push('"');
        }
        if self.children.is_empty() {
            out.push_str("/>\n");
            return;
        }
        out.push_str(">\n");
        for c in &self.children {
            c.write(out, depth + 1);
        }
        for _ in 0..depth {
            out.push_str("  ");
        }
        out.push_str("</");
        out.push_str(&self.name);
        out.push_str(">\n");
    }

    /// The element as an XML document.
    pub fn to_xml(&self) -> String {
        let mut out = String::new();
        self.write(&mut out, 0);
        out
    }
}

fn escape(v: &str) -> String {
    v.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn start(e: &BytesStart<'_>, source: &str) -> Result<Element> {
    let bad = |m: String| Error::Scene(format!("{source}: {m}"));
    let name = String::from_utf8(e.name().as_ref().to_vec())
        .map_err(|_| bad("a tag name is not UTF-8".into()))?;
    let mut el = Element::new(&name);
    for a in e.attributes() {
        let a = a.map_err(|err| bad(format!("<{name}>: {err}")))?;
        let key = String::from_utf8(a.key.as_ref().to_vec())
            .map_err(|_| bad(format!("<{name}>: an attribute name is not UTF-8")))?;
        let value = a
            .unescape_value()
            .map_err(|err| bad(format!("<{name} {key}>: {err}")))?;
        el.attrs.push((key, value.into_owned()));
    }
    Ok(el)
}

/// Parses an XML document into its root element; `source` names it in errors.
pub fn parse(text: &str, source: &str) -> Result<Element> {
    let mut reader = Reader::from_str(text);
    let mut stack: Vec<Element> = Vec::new();
    let mut root = None;
    loop {
        let event = reader.read_event().map_err(|e| {
            Error::Scene(format!(
                "{source}: not well-formed XML near byte {}: {e}",
                reader.buffer_position()
            ))
        })?;
        match event {
            Event::Start(e) => stack.push(start(&e, source)?),
            Event::Empty(e) => {
                let el = start(&e, source)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::End(_) => {
                let el = stack
                    .pop()
                    .ok_or_else(|| Error::Scene(format!("{source}: an end tag without a start")))?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(el),
                    None => root = Some(el),
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    if !stack.is_empty() {
        return Err(Error::Scene(format!(
            "{source}: <{}> is not closed",
            stack[stack.len() - 1].name
        )));
    }
    root.ok_or_else(|| Error::Scene(format!("{source}: no root element")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_document_reads_back_as_written() {
        let text = r#"<mujoco model="m"><!-- c --><worldbody><body name="a &amp; b" pos="0 0 1"><geom type="box"/></body></worldbody></mujoco>"#;
        let root = parse(text, "test").unwrap();
        assert_eq!(root.get("model"), Some("m"));
        let body = &root.child("worldbody").unwrap().children[0];
        assert_eq!(body.get("name"), Some("a & b"));
        assert_eq!(body.children[0].get("type"), Some("box"));
        let again = parse(&root.to_xml(), "again").unwrap();
        assert_eq!(again, root);
    }

    #[test]
    fn broken_documents_are_refused_with_the_place() {
        let e = parse("<mujoco><worldbody></mujoco>", "hand.xml").unwrap_err();
        assert!(e.to_string().contains("hand.xml"), "{e}");
        let e = parse("<mujoco><worldbody>", "hand.xml").unwrap_err();
        assert!(e.to_string().contains("not closed"), "{e}");
    }
}
