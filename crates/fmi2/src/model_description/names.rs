//! Variable names: the flat convention's forbidden characters and the
//! grammar of structured names (FMI 2.0 section 2.2.9).

use super::types::VariableNamingConvention;

/// Why `name` is not a legal name under the naming convention, if it is not.
pub(super) fn name_problem(name: &str, convention: VariableNamingConvention) -> Option<String> {
    if name.is_empty() {
        return Some("is empty".into());
    }
    match convention {
        VariableNamingConvention::Flat => {
            for (c, what) in [
                ('\r', "carriage return"),
                ('\n', "line feed"),
                ('\t', "tab"),
            ] {
                if name.contains(c) {
                    return Some(format!("contains a {what} character"));
                }
            }
            None
        }
        VariableNamingConvention::Structured => structured_name::check(name).err().map(|at| {
            format!(
                "is not a legal name under variableNamingConvention=\"structured\" \
                     (unexpected input at character {})",
                at + 1
            )
        }),
    }
}

/// The grammar of structured names (FMI 2.0 section 2.2.9), as a small
/// recursive-descent recogniser over characters.
mod structured_name {
    /// `Ok` or the character position where the name stops matching.
    pub fn check(name: &str) -> Result<(), usize> {
        let chars: Vec<char> = name.chars().collect();
        let mut p = Cursor { s: &chars, i: 0 };
        if p.eat_str("der(") {
            p.identifier()?;
            if p.eat(',') {
                p.unsigned()?;
            }
            p.expect(')')?;
        } else {
            p.identifier()?;
        }
        if p.i == chars.len() {
            Ok(())
        } else {
            Err(p.i)
        }
    }

    struct Cursor<'a> {
        s: &'a [char],
        i: usize,
    }

    impl Cursor<'_> {
        fn peek(&self) -> Option<char> {
            self.s.get(self.i).copied()
        }

        fn eat(&mut self, c: char) -> bool {
            if self.peek() == Some(c) {
                self.i += 1;
                true
            } else {
                false
            }
        }

        fn eat_str(&mut self, text: &str) -> bool {
            let n = text.chars().count();
            if self.s.len() >= self.i + n
                && self.s[self.i..self.i + n].iter().copied().eq(text.chars())
            {
                self.i += n;
                true
            } else {
                false
            }
        }

        fn expect(&mut self, c: char) -> Result<(), usize> {
            if self.eat(c) {
                Ok(())
            } else {
                Err(self.i)
            }
        }

        fn unsigned(&mut self) -> Result<(), usize> {
            let start = self.i;
            while self.peek().is_some_and(|c| c.is_ascii_digit()) {
                self.i += 1;
            }
            if self.i == start {
                Err(self.i)
            } else {
                Ok(())
            }
        }

        /// identifier := bname [arrayIndices] { "." bname [arrayIndices] }
        fn identifier(&mut self) -> Result<(), usize> {
            loop {
                self.bname()?;
                if self.eat('[') {
                    self.unsigned()?;
                    while self.eat(',') {
                        self.unsigned()?;
                    }
                    self.expect(']')?;
                }
                if !self.eat('.') {
                    return Ok(());
                }
            }
        }

        /// bname := nondigit { nondigit | digit } | qname
        fn bname(&mut self) -> Result<(), usize> {
            let nondigit = |c: char| c == '_' || c.is_ascii_alphabetic();
            match self.peek() {
                Some(c) if nondigit(c) => {
                    self.i += 1;
                    while self
                        .peek()
                        .is_some_and(|c| nondigit(c) || c.is_ascii_digit())
                    {
                        self.i += 1;
                    }
                    Ok(())
                }
                Some('\'') => self.qname(),
                _ => Err(self.i),
            }
        }

        /// qname := "'" ( qchar | escape ) { qchar | escape } "'"
        fn qname(&mut self) -> Result<(), usize> {
            self.expect('\'')?;
            let start = self.i;
            loop {
                match self.peek() {
                    Some('\'') if self.i > start => {
                        self.i += 1;
                        return Ok(());
                    }
                    Some('\\') => {
                        self.i += 1;
                        match self.peek() {
                            Some(
                                '\'' | '"' | '?' | '\\' | 'a' | 'b' | 'f' | 'n' | 'r' | 't' | 'v',
                            ) => self.i += 1,
                            _ => return Err(self.i),
                        }
                    }
                    Some(c)
                        if c.is_ascii_alphanumeric()
                            || "_!#$%&()*+,-./:;<>=?@[]^{}|~ ".contains(c) =>
                    {
                        self.i += 1
                    }
                    _ => return Err(self.i),
                }
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::check;

        #[test]
        fn structured_names_follow_the_grammar() {
            for ok in [
                "x",
                "tcl1.theta",
                "der(tcl1.theta)",
                "der(x,2)",
                "a[1].b[2,3]",
                "'quoted name!'",
                "a.'b c'.d",
                "_x9",
            ] {
                assert_eq!(check(ok), Ok(()), "{ok}");
            }
            assert_eq!(check("a..b"), Err(2));
            assert_eq!(check("1a"), Err(0));
            assert_eq!(check("a b"), Err(1));
            assert_eq!(check("der(x"), Err(5));
            assert_eq!(check("a[]"), Err(2));
            assert_eq!(check("''"), Err(1));
        }
    }
}
