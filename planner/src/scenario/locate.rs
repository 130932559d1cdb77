//! Turn a field path into a line and column of a TOML file, through a
//! span-preserving parse. Only run once validation has found a problem, so
//! a valid file is parsed once.

use toml_edit::{Document, Item, Table, Value};

use super::validate::{FieldPath, Seg};

/// 1-based line and column (in characters) of a byte offset.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

pub struct TomlLocator<'a> {
    text: &'a str,
    doc: Document<&'a str>,
}

enum At<'d> {
    Table(&'d Table),
    Item(&'d Item),
    Value(&'d Value),
}

impl<'a> TomlLocator<'a> {
    pub fn new(text: &'a str) -> Option<Self> {
        Document::parse(text).ok().map(|doc| TomlLocator { text, doc })
    }

    /// The deepest part of `path` that the file spells out.
    pub fn find(&self, path: &FieldPath) -> Option<(usize, usize)> {
        let mut at = At::Table(self.doc.as_table());
        let mut span = None;
        for seg in &path.0 {
            if let At::Item(Item::Table(t)) = at {
                at = At::Table(t);
            }
            let next = match (&at, seg) {
                (At::Table(t), Seg::Key(k)) => {
                    if let Some(key) = t.key(k) {
                        span = key.span().map(|r| r.start).or(span);
                    }
                    t.get(k).map(At::Item)
                }
                (At::Item(Item::Value(Value::InlineTable(t))), Seg::Key(k)) => t.get(k).map(At::Value),
                (At::Item(Item::ArrayOfTables(a)), Seg::Index(i)) => a.get(*i).map(|t| {
                    span = t.span().map(|r| r.start).or(span);
                    At::Table(t)
                }),
                (At::Item(Item::Value(Value::Array(a))), Seg::Index(i)) => a.get(*i).map(At::Value),
                (At::Value(Value::InlineTable(t)), Seg::Key(k)) => t.get(k).map(At::Value),
                (At::Value(Value::Array(a)), Seg::Index(i)) => a.get(*i).map(At::Value),
                _ => None,
            };
            let Some(next) = next else { break };
            match &next {
                At::Value(v) => span = v.span().map(|r| r.start).or(span),
                At::Item(Item::Value(v)) => span = v.span().map(|r| r.start).or(span),
                _ => {}
            }
            at = next;
        }
        span.map(|s| line_col(self.text, s))
    }
}
