//! A bounds-checked little-endian reader: every read either succeeds or returns a
//! [`DecodeError`] naming the field and its offset in the datagram. Nothing here can panic.

use crate::DecodeError;

/// Reads little-endian values from a byte slice. `base` is the offset of `buf[0]` within the
/// datagram, so errors report datagram offsets even inside a sub-reader.
#[derive(Debug, Clone)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    base: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8], base: usize) -> Self {
        Self { buf, pos: 0, base }
    }

    /// The datagram offset of the next byte.
    pub(crate) fn offset(&self) -> usize {
        self.base + self.pos
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn take(&mut self, what: &'static str, n: usize) -> Result<&'a [u8], DecodeError> {
        let have = self.remaining();
        if n > have {
            return Err(DecodeError::Truncated {
                what,
                offset: self.offset(),
                need: n,
                have,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], DecodeError> {
        let s = self.take(what, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self, what: &'static str) -> Result<u8, DecodeError> {
        Ok(self.array::<1>(what)?[0])
    }
    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i16(&mut self, what: &'static str) -> Result<i16, DecodeError> {
        Ok(i16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u64(&mut self, what: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn vec3(&mut self, what: &'static str) -> Result<[f32; 3], DecodeError> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }
    pub(crate) fn vec4(&mut self, what: &'static str) -> Result<[f32; 4], DecodeError> {
        Ok([
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
        ])
    }

    /// An i32 element count, checked to be non-negative and to fit in the bytes left when
    /// every element takes at least `min_element_bytes` (so a hostile count cannot make us
    /// allocate).
    pub(crate) fn count(
        &mut self,
        what: &'static str,
        min_element_bytes: usize,
    ) -> Result<usize, DecodeError> {
        let offset = self.offset();
        let n = self.i32(what)?;
        if n < 0 {
            return Err(DecodeError::BadCount {
                what,
                offset,
                count: n as i64,
                reason: "negative",
            });
        }
        let n = n as usize;
        if min_element_bytes > 0 && n.saturating_mul(min_element_bytes) > self.remaining() {
            return Err(DecodeError::BadCount {
                what,
                offset,
                count: n as i64,
                reason: "more elements than the bytes left can hold",
            });
        }
        Ok(n)
    }

    /// A NUL-terminated string (the NUL is consumed). Invalid UTF-8 is replaced, not refused.
    pub(crate) fn cstr(&mut self, what: &'static str) -> Result<String, DecodeError> {
        let rest = &self.buf[self.pos..];
        match rest.iter().position(|&b| b == 0) {
            Some(end) => {
                let s = String::from_utf8_lossy(&rest[..end]).into_owned();
                self.pos += end + 1;
                Ok(s)
            }
            None => Err(DecodeError::UnterminatedString {
                what,
                offset: self.offset(),
                have: rest.len(),
            }),
        }
    }

    /// A fixed-size NUL-padded string field of `n` bytes.
    pub(crate) fn fixed_str(
        &mut self,
        what: &'static str,
        n: usize,
    ) -> Result<String, DecodeError> {
        let s = self.take(what, n)?;
        let end = s.iter().position(|&b| b == 0).unwrap_or(s.len());
        Ok(String::from_utf8_lossy(&s[..end]).into_owned())
    }

    /// A sub-reader over the next `n` bytes (a 4.1 section of declared size).
    pub(crate) fn sub(&mut self, what: &'static str, n: usize) -> Result<Reader<'a>, DecodeError> {
        let base = self.offset();
        let s = self.take(what, n)?;
        Ok(Reader::new(s, base))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_reports_offsets() {
        let b = [1u8, 0, 2, 0, 0, 0, b'a', b'b', 0, 9];
        let mut r = Reader::new(&b, 4);
        assert_eq!(r.u16("a").ok(), Some(1));
        assert_eq!(r.i32("b").ok(), Some(2));
        assert_eq!(r.cstr("s").ok().as_deref(), Some("ab"));
        assert_eq!(r.offset(), 13);
        match r.u32("tail") {
            Err(DecodeError::Truncated {
                offset, need, have, ..
            }) => assert_eq!((offset, need, have), (13, 4, 1)),
            other => panic!("expected truncation, got {other:?}"),
        }
    }

    #[test]
    fn hostile_counts_are_refused() {
        let b = (-1i32).to_le_bytes();
        assert!(matches!(
            Reader::new(&b, 0).count("n", 4),
            Err(DecodeError::BadCount { .. })
        ));
        let b = 1000i32.to_le_bytes();
        assert!(matches!(
            Reader::new(&b, 0).count("n", 4),
            Err(DecodeError::BadCount { .. })
        ));
        let b = [b'x'; 5];
        assert!(matches!(
            Reader::new(&b, 0).cstr("s"),
            Err(DecodeError::UnterminatedString { .. })
        ));
    }
}
