//! The judge's name tables as clap values: the judge knows no clap, so the
//! names, aliases and help lines come from its enums and only meet clap here.

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use sledge_judge::plan::{BuiltinSequence, PlanError, Preset};

/// `--controller NAME`: a preset by name or alias.
pub fn preset() -> impl TypedValueParser<Value = Preset> {
    PossibleValuesParser::new(Preset::ALL.map(|p| {
        PossibleValue::new(p.name())
            .aliases(p.aliases())
            .help(p.about())
    }))
    .try_map(|s| Preset::from_name(&s))
}

/// `run NAME`: a built-in sequence.
pub fn sequence() -> impl TypedValueParser<Value = BuiltinSequence> {
    PossibleValuesParser::new(
        BuiltinSequence::ALL.map(|b| PossibleValue::new(b.name()).help(b.about())),
    )
    .try_map(|s| {
        BuiltinSequence::from_name(&s).ok_or_else(|| PlanError::UnknownSequence(s.clone()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Arg, Command};

    fn parse<T: Clone + Send + Sync + 'static>(
        parser: impl TypedValueParser<Value = T>,
        v: &str,
    ) -> Result<T, clap::Error> {
        Command::new("t")
            .arg(Arg::new("x").value_parser(parser))
            .try_get_matches_from(["t", v])
            .map(|m| m.get_one::<T>("x").cloned().unwrap())
    }

    #[test]
    fn every_name_and_alias_parses_and_nothing_else() {
        for p in Preset::ALL {
            assert_eq!(parse(preset(), p.name()).unwrap(), p);
            for a in p.aliases() {
                assert_eq!(parse(preset(), a).unwrap(), p);
            }
        }
        assert!(parse(preset(), "PI").is_err());
        for b in BuiltinSequence::ALL {
            assert_eq!(parse(sequence(), b.name()).unwrap(), b);
        }
        assert!(parse(sequence(), "campaign").is_err());
    }
}
