//! Bounded little-endian reads from a message's bytes: what ROS 1 serialisation and CDR share
//! (CDR adds alignment, [`super::cdr`]). A read past the end is an error naming the byte.

/// A problem in a message.
type Parsed<T> = Result<T, String>;

/// A cursor over one message.
pub struct LeReader<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> LeReader<'a> {
    /// Reads `data` from byte `at`.
    pub fn new(data: &'a [u8], at: usize) -> Self {
        Self { data, at }
    }

    /// The next byte's offset.
    pub fn at(&self) -> usize {
        self.at
    }

    /// Skips `n` bytes (a read after them fails if they ran past the end).
    pub fn skip(&mut self, n: usize) {
        self.at = self.at.saturating_add(n);
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize) -> Parsed<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| format!("message cut off at byte {}", self.at))?;
        let bytes = &self.data[self.at..end];
        self.at = end;
        Ok(bytes)
    }

    fn array<const N: usize>(&mut self) -> Parsed<[u8; N]> {
        Ok(self.take(N)?.try_into().expect("take gives N bytes"))
    }

    /// A `uint8`.
    pub fn u8(&mut self) -> Parsed<u8> {
        Ok(self.take(1)?[0])
    }

    /// A `uint32`.
    pub fn u32(&mut self) -> Parsed<u32> {
        self.array().map(u32::from_le_bytes)
    }

    /// An `int32`.
    pub fn i32(&mut self) -> Parsed<i32> {
        self.array().map(i32::from_le_bytes)
    }

    /// A `float32`.
    pub fn f32(&mut self) -> Parsed<f32> {
        self.array().map(f32::from_le_bytes)
    }

    /// A `float64`.
    pub fn f64(&mut self) -> Parsed<f64> {
        self.array().map(f64::from_le_bytes)
    }

    /// A `u32` length, then that many bytes (a string's or a `uint8[]`'s).
    pub fn counted(&mut self) -> Parsed<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }
}
