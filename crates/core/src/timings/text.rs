//! A timing file's bytes as text: UTF-8 with or without a byte-order mark, or UTF-16 (Praat
//! writes UTF-16 with a BOM when a label needs it); anything else is an error naming the line.

use super::{At, Error, ErrorKind};

pub fn decode(bytes: &[u8]) -> Result<String, Error> {
    match bytes {
        [0xEF, 0xBB, 0xBF, rest @ ..] => utf8(rest),
        [0xFF, 0xFE, rest @ ..] => utf16(rest, u16::from_le_bytes),
        [0xFE, 0xFF, rest @ ..] => utf16(rest, u16::from_be_bytes),
        // UTF-16 without a BOM: ASCII in it is every other byte zero, which UTF-8 would
        // take for NUL characters and no format has.
        _ if bytes.len() >= 2 && bytes[1] == 0 && bytes[0] != 0 => utf16(bytes, u16::from_le_bytes),
        _ if bytes.len() >= 2 && bytes[0] == 0 && bytes[1] != 0 => utf16(bytes, u16::from_be_bytes),
        _ => utf8(bytes),
    }
}

fn utf8(bytes: &[u8]) -> Result<String, Error> {
    match std::str::from_utf8(bytes) {
        Ok(text) => Ok(text.to_owned()),
        Err(e) => {
            let good = &bytes[..e.valid_up_to()];
            let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
            let byte = bytes[e.valid_up_to()];
            Err(Error::at(
                At::Line(line),
                ErrorKind::Encoding {
                    detail: format!("byte 0x{byte:02X} is not UTF-8"),
                },
            ))
        }
    }
}

fn utf16(bytes: &[u8], unit: fn([u8; 2]) -> u16) -> Result<String, Error> {
    // The line is counted only for an error, in the text decoded so far.
    let bad = |text: &str, detail: &str| {
        Error::at(
            At::Line(text.matches('\n').count() + 1),
            ErrorKind::Encoding {
                detail: detail.to_owned(),
            },
        )
    };
    let mut text = String::with_capacity(bytes.len() / 2);
    let units = bytes.chunks_exact(2).map(|p| unit([p[0], p[1]]));
    for c in char::decode_utf16(units) {
        match c {
            Ok(c) => text.push(c),
            Err(_) => return Err(bad(&text, "a lone UTF-16 surrogate")),
        }
    }
    if bytes.len() % 2 == 1 {
        return Err(bad(&text, "UTF-16 with an odd number of bytes"));
    }
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn utf16le_bom(s: &str) -> Vec<u8> {
        let mut b = vec![0xFF, 0xFE];
        b.extend(s.encode_utf16().flat_map(u16::to_le_bytes));
        b
    }

    #[test]
    fn utf8_with_and_without_bom() {
        assert_eq!(decode("a\u{259}".as_bytes()).unwrap(), "aə");
        assert_eq!(decode(b"\xEF\xBB\xBFx = 1").unwrap(), "x = 1");
    }

    #[test]
    fn utf16_both_orders_with_bom_and_le_without() {
        let s = "File type = \"ooTextFile\"\ntext = \"ə\"\n";
        assert_eq!(decode(&utf16le_bom(s)).unwrap(), s);
        let mut be = vec![0xFE, 0xFF];
        be.extend(s.encode_utf16().flat_map(u16::to_be_bytes));
        assert_eq!(decode(&be).unwrap(), s);
        let le: Vec<u8> = s.encode_utf16().flat_map(u16::to_le_bytes).collect();
        assert_eq!(decode(&le).unwrap(), s);
    }

    #[test]
    fn latin1_is_an_error_naming_its_line() {
        let e = decode(b"0 1 sil\n1 2 caf\xE9\n").unwrap_err().to_string();
        assert_eq!(
            e,
            "line 2: it is neither UTF-8 nor UTF-16 text (byte 0xE9 is not UTF-8); save it as UTF-8"
        );
    }

    #[test]
    fn broken_utf16_is_an_error() {
        let mut b = utf16le_bom("a\nb");
        b.extend([0x00, 0xD8]); // a lone high surrogate on line 2
        let e = decode(&b).unwrap_err().to_string();
        assert!(e.starts_with("line 2: "), "{e}");
        let mut odd = utf16le_bom("a\n");
        odd.push(0x41);
        assert!(decode(&odd).is_err());
    }
}
