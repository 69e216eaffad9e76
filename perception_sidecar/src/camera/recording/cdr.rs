//! Reading CDR-serialised ROS 2 messages (XCDR1, as rosbag2 stores them): a 4-byte
//! encapsulation header (`00 01`: little endian), then each value aligned to its own size
//! relative to the byte after the header. Strings are a u32 length counting their NUL, then
//! the bytes; sequences a u32 count, then the elements. Padding is not checked (writers leave
//! garbage in it).

use super::le_reader::LeReader;

/// A problem in a message.
type Parsed<T> = Result<T, String>;

/// The encapsulation header's length: alignment counts from the byte after it.
const HEADER: usize = 4;

/// A reader of one message.
pub struct Cdr<'a> {
    r: LeReader<'a>,
}

impl<'a> Cdr<'a> {
    /// The message `data`, refused unless its encapsulation is little-endian CDR.
    pub fn new(data: &'a [u8]) -> Parsed<Self> {
        match data.get(..2) {
            Some([0x00, 0x01]) => Ok(Self {
                r: LeReader::new(data, HEADER),
            }),
            Some([0x00, 0x00]) => Err("big-endian CDR is not read".into()),
            _ => Err("not a CDR message (no encapsulation header)".into()),
        }
    }

    fn align(&mut self, n: usize) {
        let offset = self.r.at() - HEADER;
        self.r.skip((n - offset % n) % n);
    }

    /// A `uint8` (or `bool`).
    pub fn u8(&mut self) -> Parsed<u8> {
        self.r.u8()
    }

    /// A `uint32`.
    pub fn u32(&mut self) -> Parsed<u32> {
        self.align(4);
        self.r.u32()
    }

    /// An `int32`.
    pub fn i32(&mut self) -> Parsed<i32> {
        self.align(4);
        self.r.i32()
    }

    /// A `string`, without its NUL.
    pub fn string(&mut self) -> Parsed<String> {
        let bytes = self.bytes()?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        Ok(String::from_utf8_lossy(text).into_owned())
    }

    /// A `uint8[]` sequence.
    pub fn bytes(&mut self) -> Parsed<&'a [u8]> {
        self.align(4);
        self.r.counted()
    }

    /// A `std_msgs/Header`: its stamp (ns) and frame id.
    pub fn header(&mut self) -> Parsed<(i64, String)> {
        let sec = self.i32()?;
        let nanosec = self.u32()?;
        let frame = self.string()?;
        Ok((i64::from(sec) * 1_000_000_000 + i64::from(nanosec), frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_align_after_the_encapsulation_header() {
        // u8 7, then a string "ab" (u32 3 at offset 4 past the header), then u32 9.
        let msg = [
            0, 1, 0, 0, 7, 0xaa, 0xbb, 0xcc, 3, 0, 0, 0, b'a', b'b', 0, 0xdd, 9, 0, 0, 0,
        ];
        let mut c = Cdr::new(&msg).unwrap();
        assert_eq!(c.u8().unwrap(), 7);
        assert_eq!(c.string().unwrap(), "ab");
        assert_eq!(c.u32().unwrap(), 9);
        assert!(c.u32().is_err());
        assert!(Cdr::new(&[0, 0, 0, 0]).is_err());
    }
}
