//! A read-only reader of SQLite tables, from the file format alone
//! (<https://www.sqlite.org/fileformat2.html>): what a rosbag2 `.db3` needs and nothing more —
//! table b-trees (interior and leaf pages), overflow chains, the record format. Indexes,
//! WAL files and writing are not read. Every offset is checked: a file cut short or corrupt
//! is an error, never a panic.
//!
//! A crate was the first choice: `rusqlite` needs SQLite ≥ 3.45 or its bundled 9.8 MB C
//! amalgamation (a minute of one core per build profile); Debian 12's is 3.40.

use std::collections::HashMap;

/// A problem in the file.
type Parsed<T> = Result<T, String>;

/// The deepest table b-tree read (SQLite's own trees of a few GB are 4–5 levels deep).
const MAX_DEPTH: usize = 20;

/// One column's value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// NULL.
    Null,
    /// An integer.
    Integer(i64),
    /// A float.
    Real(f64),
    /// Text (UTF-8).
    Text(String),
    /// A BLOB.
    Blob(Vec<u8>),
}

impl Value {
    /// The integer, if it is one.
    pub fn integer(&self) -> Option<i64> {
        match self {
            Self::Integer(i) => Some(*i),
            _ => None,
        }
    }

    /// The BLOB, if it is one.
    pub fn blob(&self) -> Option<&[u8]> {
        match self {
            Self::Blob(b) => Some(b),
            _ => None,
        }
    }
}

/// An SQLite database file, read whole.
pub struct Database {
    bytes: Vec<u8>,
    page_size: usize,
    usable: usize,
    tables: HashMap<String, u32>,
}

/// The SQLite varint at `at`: its value and the offset after it.
fn varint(b: &[u8], at: usize) -> Parsed<(u64, usize)> {
    let mut v = 0u64;
    for k in 0..9 {
        let c = *b.get(at + k).ok_or("a varint runs past its page")?;
        if k == 8 {
            return Ok(((v << 8) | u64::from(c), at + 9));
        }
        v = (v << 7) | u64::from(c & 0x7f);
        if c < 0x80 {
            return Ok((v, at + k + 1));
        }
    }
    unreachable!("the ninth byte returns")
}

/// Big-endian u16 at `at`.
fn be16(b: &[u8], at: usize) -> Parsed<usize> {
    b.get(at..at + 2)
        .map(|s| usize::from(u16::from_be_bytes([s[0], s[1]])))
        .ok_or_else(|| format!("a page ends before byte {}", at + 2))
}

/// Big-endian u32 at `at`.
fn be32(b: &[u8], at: usize) -> Parsed<u32> {
    b.get(at..at + 4)
        .map(|s| u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| format!("a page ends before byte {}", at + 4))
}

impl Database {
    /// Parses `bytes`, a whole database file: refused unless it is SQLite 3 in UTF-8 with a
    /// rollback journal (no WAL) and as long as its header says.
    pub fn new(bytes: Vec<u8>) -> Parsed<Self> {
        if bytes.len() < 100 || &bytes[..16] != b"SQLite format 3\0" {
            return Err("not an SQLite 3 database".into());
        }
        let page_size = match be16(&bytes, 16)? {
            1 => 65536,
            n if n >= 512 && n.is_power_of_two() => n,
            n => return Err(format!("page size {n} is not one SQLite writes")),
        };
        if bytes[18] == 2 || bytes[19] == 2 {
            return Err("it is in WAL mode (its newest pages may sit in a -wal file)".into());
        }
        if be32(&bytes, 56)? != 1 {
            return Err("its text is not UTF-8".into());
        }
        let pages = be32(&bytes, 28)? as usize;
        if pages == 0 || pages.saturating_mul(page_size) > bytes.len() {
            return Err(format!(
                "cut short: its header counts {pages} pages of {page_size} bytes, the file has {} bytes",
                bytes.len()
            ));
        }
        let usable = page_size - usize::from(bytes[20]);
        if usable < 480 {
            return Err(format!("{usable} usable bytes per page: SQLite needs 480"));
        }
        let mut db = Self {
            bytes,
            page_size,
            usable,
            tables: HashMap::new(),
        };
        for (rowid, payload) in db.rows_at(1)? {
            let row = record(&payload, rowid)?;
            if let [Value::Text(kind), Value::Text(name), _, Value::Integer(root), ..] = &row[..] {
                if kind == "table" {
                    let root = u32::try_from(*root).map_err(|_| "a table's root is negative")?;
                    db.tables.insert(name.clone(), root);
                }
            }
        }
        Ok(db)
    }

    /// Page `n` (1-based).
    fn page(&self, n: u32) -> Parsed<&[u8]> {
        let start = (n as usize)
            .checked_sub(1)
            .ok_or("a page number is 0")?
            .checked_mul(self.page_size)
            .ok_or("a page number overflows")?;
        self.bytes
            .get(start..start + self.page_size)
            .ok_or_else(|| format!("page {n} lies past the file's end (cut short?)"))
    }

    /// Every row of table `name`: its columns, the rowid in place of an `INTEGER PRIMARY KEY`
    /// (which SQLite stores as NULL), in rowid order.
    pub fn table(&self, name: &str) -> Parsed<Vec<Vec<Value>>> {
        let root = *self
            .tables
            .get(name)
            .ok_or_else(|| format!("no table `{name}`"))?;
        self.rows_at(root)?
            .into_iter()
            .map(|(rowid, payload)| record(&payload, rowid))
            .collect::<Parsed<_>>()
            .map_err(|e| format!("table `{name}`: {e}"))
    }

    /// (rowid, payload) of the table b-tree rooted at page `root`.
    fn rows_at(&self, root: u32) -> Parsed<Vec<(i64, Vec<u8>)>> {
        let mut rows = Vec::new();
        let mut pages = 0usize;
        self.walk(root, 0, &mut pages, &mut rows)?;
        Ok(rows)
    }

    fn walk(
        &self,
        n: u32,
        depth: usize,
        pages: &mut usize,
        rows: &mut Vec<(i64, Vec<u8>)>,
    ) -> Parsed<()> {
        *pages += 1;
        if depth > MAX_DEPTH || *pages > self.bytes.len() / self.page_size {
            return Err("its b-tree loops or runs too deep (corrupt)".into());
        }
        let p = self.page(n)?;
        let h = if n == 1 { 100 } else { 0 };
        let kind = *p.get(h).ok_or("a page is empty")?;
        let cells = be16(p, h + 3)?;
        match kind {
            0x05 => {
                for i in 0..cells {
                    let cell = be16(p, h + 12 + 2 * i)?;
                    self.walk(be32(p, cell)?, depth + 1, pages, rows)?;
                }
                self.walk(be32(p, h + 8)?, depth + 1, pages, rows)
            }
            0x0d => {
                for i in 0..cells {
                    let cell = be16(p, h + 8 + 2 * i)?;
                    let (len, at) = varint(p, cell)?;
                    let (rowid, at) = varint(p, at)?;
                    rows.push((rowid as i64, self.payload(p, at, len as usize)?));
                }
                Ok(())
            }
            other => Err(format!("page {n} is of type {other:#x}, not a table page")),
        }
    }

    /// A cell's payload of `len` bytes starting at `at` on page `p`, with its overflow pages.
    fn payload(&self, p: &[u8], at: usize, len: usize) -> Parsed<Vec<u8>> {
        if len > self.bytes.len() {
            return Err(format!(
                "a cell claims {len} bytes, more than the whole file"
            ));
        }
        let u = self.usable;
        let max_local = u - 35;
        let local = if len <= max_local {
            len
        } else {
            let min_local = (u - 12) * 32 / 255 - 23;
            let k = min_local + (len - min_local) % (u - 4);
            if k <= max_local {
                k
            } else {
                min_local
            }
        };
        let mut out = p
            .get(at..at + local)
            .ok_or("a cell runs past its page")?
            .to_vec();
        if local == len {
            return Ok(out);
        }
        out.reserve(len - local);
        let mut next = be32(p, at + local)?;
        while out.len() < len {
            let q = self.page(next)?;
            next = be32(q, 0)?;
            let take = (u - 4).min(len - out.len());
            out.extend_from_slice(q.get(4..4 + take).ok_or("an overflow page is short")?);
            if next == 0 && out.len() < len {
                return Err("an overflow chain ends early".into());
            }
        }
        Ok(out)
    }
}

/// The columns of a record; column 0 stored as NULL takes the row's `rowid`.
fn record(payload: &[u8], rowid: i64) -> Parsed<Vec<Value>> {
    let (header_len, mut at) = varint(payload, 0)?;
    let header_len = header_len as usize;
    let mut types = Vec::new();
    while at < header_len {
        let (t, next) = varint(payload, at)?;
        types.push(t);
        at = next;
    }
    let mut body = header_len;
    let mut take = |n: usize| -> Parsed<&[u8]> {
        let bytes = payload
            .get(body..body + n)
            .ok_or("a record runs past its payload")?;
        body += n;
        Ok(bytes)
    };
    let mut columns = Vec::with_capacity(types.len());
    for t in types {
        columns.push(match t {
            0 => Value::Null,
            1..=6 => {
                let n = [1, 2, 3, 4, 6, 8][t as usize - 1];
                let bytes = take(n)?;
                let mut v = i64::from(bytes[0] as i8);
                for b in &bytes[1..] {
                    v = (v << 8) | i64::from(*b);
                }
                Value::Integer(v)
            }
            7 => Value::Real(f64::from_be_bytes(take(8)?.try_into().expect("8 bytes"))),
            8 | 9 => Value::Integer(t as i64 - 8),
            t if t >= 12 && t % 2 == 0 => Value::Blob(take((t as usize - 12) / 2)?.to_vec()),
            t if t >= 13 => Value::Text(
                String::from_utf8(take((t as usize - 13) / 2)?.to_vec())
                    .map_err(|_| "a text column is not UTF-8")?,
            ),
            t => return Err(format!("serial type {t} is reserved")),
        });
    }
    if columns.first() == Some(&Value::Null) {
        columns[0] = Value::Integer(rowid);
    }
    Ok(columns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_read_as_sqlite_writes_them() {
        assert_eq!(varint(&[0x05], 0), Ok((5, 1)));
        assert_eq!(varint(&[0x81, 0x00], 0), Ok((128, 2)));
        assert_eq!(varint(&[0xff; 9], 0), Ok((u64::MAX, 9)));
        assert!(varint(&[0x81], 0).is_err());
    }

    #[test]
    fn a_record_reads_every_serial_type() {
        // Header: length 6, then NULL (rowid), int8 −2, int16 300, text "ab", blob [7].
        let payload = [6, 0, 1, 2, 17, 14, 0xfe, 0x01, 0x2c, b'a', b'b', 7];
        assert_eq!(
            record(&payload, 42).unwrap(),
            vec![
                Value::Integer(42),
                Value::Integer(-2),
                Value::Integer(300),
                Value::Text("ab".into()),
                Value::Blob(vec![7]),
            ]
        );
        assert!(record(&payload[..10], 1).is_err());
    }
}
