//! Enumerated choices (device, dataset format, refinement method, split, camera poses) spelled
//! once: [`choice!`](crate::choice!) declares the enum with each value's name and aliases, and
//! derives from that one table its `name()`, `ALL`, `FromStr` (an error naming the values),
//! `Display`, serde by name (the config files and outputs) and clap's `ValueEnum` (the command
//! line: `--help` lists the values with their doc comments as help).

pub use clap;
pub use serde;

/// A value that is none of a choice's names.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what} `{given}`: expected {expected}")]
pub struct UnknownChoice {
    /// What the choice is (`device`, `dataset format`, ...).
    pub what: &'static str,
    /// The value given.
    pub given: String,
    /// The names it may take, as a sentence (`cpu, wgpu or cuda`).
    pub expected: String,
}

/// `a, b or c`.
pub fn expected(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [one] => one.to_string(),
        [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
    }
}

/// Declares a choice enum: `Variant = "name" | "alias"`, each with its doc comment (the
/// command line's help for the value). See the module documentation for what it derives.
#[macro_export]
macro_rules! choice {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident ($what:literal) {
            $(
                $(#[doc = $doc:literal])*
                $variant:ident = $spelling:literal $(| $alias:literal)*
            ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        $vis enum $name {
            $( $(#[doc = $doc])* $variant, )+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [Self] = &[$(Self::$variant),+];

            /// The value's name: on the command line, in config files and in outputs.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $spelling,)+
                }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::UnknownChoice;
            fn from_str(s: &str) -> ::std::result::Result<Self, Self::Err> {
                $(
                    if s == $spelling $(|| s == $alias)* {
                        return Ok(Self::$variant);
                    }
                )+
                Err($crate::UnknownChoice {
                    what: $what,
                    given: s.to_string(),
                    expected: $crate::expected(&[$($spelling),+]),
                })
            }
        }

        impl $crate::clap::ValueEnum for $name {
            fn value_variants<'a>() -> &'a [Self] {
                Self::ALL
            }
            fn to_possible_value(&self) -> Option<$crate::clap::builder::PossibleValue> {
                use $crate::clap::builder::PossibleValue;
                Some(match self {
                    $(Self::$variant => PossibleValue::new($spelling)
                        $(.alias($alias))*
                        .help(concat!($($doc),*).trim()),)+
                })
            }
        }

        impl $crate::serde::Serialize for $name {
            fn serialize<S: $crate::serde::Serializer>(
                &self,
                s: S,
            ) -> ::std::result::Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> $crate::serde::Deserialize<'de> for $name {
            fn deserialize<D: $crate::serde::Deserializer<'de>>(
                d: D,
            ) -> ::std::result::Result<Self, D::Error> {
                let s = <String as $crate::serde::Deserialize>::deserialize(d)?;
                s.parse().map_err(<D::Error as $crate::serde::de::Error>::custom)
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use clap::ValueEnum;

    crate::choice! {
        /// A test choice.
        pub enum Fruit ("fruit") {
            /// A red one
            /// (two lines).
            Apple = "apple" | "malus",
            /// A yellow one.
            Banana = "banana",
            Cherry = "cherry+stone",
        }
    }

    #[test]
    fn one_table_gives_names_parsing_serde_and_the_command_line() {
        assert_eq!(Fruit::ALL, [Fruit::Apple, Fruit::Banana, Fruit::Cherry]);
        for f in Fruit::ALL {
            assert_eq!(f.name().parse::<Fruit>().unwrap(), *f);
            assert_eq!(f.to_string(), f.name());
            let json = serde_json::to_string(f).unwrap();
            assert_eq!(json, format!("\"{}\"", f.name()));
            assert_eq!(serde_json::from_str::<Fruit>(&json).unwrap(), *f);
            assert_eq!(Fruit::from_str(f.name(), false).unwrap(), *f);
        }
        assert_eq!("malus".parse::<Fruit>().unwrap(), Fruit::Apple);
        assert_eq!(Fruit::from_str("malus", false).unwrap(), Fruit::Apple);
        let e = "kiwi".parse::<Fruit>().unwrap_err().to_string();
        assert_eq!(e, "fruit `kiwi`: expected apple, banana or cherry+stone");
        let e = serde_json::from_str::<Fruit>("\"kiwi\"")
            .unwrap_err()
            .to_string();
        assert!(e.contains("expected apple, banana or cherry+stone"), "{e}");
        let help = Fruit::Apple.to_possible_value().unwrap();
        assert_eq!(
            help.get_help().unwrap().to_string(),
            "A red one (two lines)."
        );
        assert!(
            Fruit::Cherry
                .to_possible_value()
                .unwrap()
                .get_help()
                .is_none_or(|h| h.to_string().is_empty())
        );
    }
}
