//! Typed values of variables, and their text form (`NAME=VALUE` on a
//! command line, a start value from a Python caller, a cell of a table).

use std::fmt;

use crate::error::Fmi2Error;
use crate::instance::{Instance, InterfaceKind};
use crate::model_description::{
    EnumerationItem, ModelDescription, ScalarVariable, SimpleTypeKind, VariableKind, VariableType,
};

/// The value of one variable, of one of the four FMI 2.0 access types
/// (Enumeration values are `Integer`).
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `fmi2Real`.
    Real(f64),
    /// `fmi2Integer` (also Enumeration).
    Integer(i32),
    /// `fmi2Boolean`.
    Boolean(bool),
    /// `fmi2String`.
    String(String),
}

impl Value {
    /// Reads `text` as a value of `variable`, by its type: a finite number
    /// for Real; an integer for Integer; the value or the name of one of
    /// its items (from the variable's declared type in `md`) for
    /// Enumeration; `true`/`false`/`1`/`0` for Boolean; the text itself for
    /// String.
    pub fn parse(
        text: &str,
        variable: &ScalarVariable,
        md: &ModelDescription,
    ) -> Result<Value, ValueError> {
        let trimmed = text.trim();
        let bad = |expected: String| ValueError {
            variable: variable.name.clone(),
            variable_type: variable.variable_type(),
            text: text.to_string(),
            expected,
        };
        match &variable.kind {
            VariableKind::Real(_) => match trimmed.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Value::Real(x)),
                Ok(_) => Err(bad("a finite number".into())),
                Err(_) => Err(bad("a number".into())),
            },
            VariableKind::Integer(_) => parse_integer(trimmed)
                .map(Value::Integer)
                .ok_or_else(|| bad("an integer".into())),
            VariableKind::Enumeration(_) => {
                let items = enumeration_items(variable, md);
                let found = match parse_integer(trimmed) {
                    Some(i) => match items {
                        // A type the model description does not declare
                        // is reported by `fmu validate`; the value is
                        // passed on as given.
                        None => Some(i),
                        Some(items) => items.iter().find(|it| it.value == i).map(|it| it.value),
                    },
                    None => items
                        .and_then(|items| items.iter().find(|it| it.name == trimmed))
                        .map(|it| it.value),
                };
                found
                    .map(Value::Integer)
                    .ok_or_else(|| bad(expected_item(items, true)))
            }
            VariableKind::Boolean(_) => match trimmed {
                "true" | "1" | "1.0" => Ok(Value::Boolean(true)),
                "false" | "0" | "0.0" => Ok(Value::Boolean(false)),
                _ => Err(bad("true, false, 1 or 0".into())),
            },
            VariableKind::String(_) => Ok(Value::String(text.to_string())),
        }
    }

    /// A number as a value of `variable` (a cell of an input table): Real
    /// needs a finite number, Integer an integral value in range,
    /// Enumeration the value of one of its items (from `md`), Boolean 0 or
    /// 1; String is not a number.
    pub fn from_number(
        x: f64,
        variable: &ScalarVariable,
        md: &ModelDescription,
    ) -> Result<Value, ValueError> {
        let bad = |expected: String| ValueError {
            variable: variable.name.clone(),
            variable_type: variable.variable_type(),
            text: format!("{x}"),
            expected,
        };
        let integral = x.fract() == 0.0 && x >= f64::from(i32::MIN) && x <= f64::from(i32::MAX);
        match variable.variable_type() {
            VariableType::Real if x.is_finite() => Ok(Value::Real(x)),
            VariableType::Real => Err(bad("a finite number".into())),
            VariableType::Integer if integral => Ok(Value::Integer(x as i32)),
            VariableType::Integer => Err(bad("an integer".into())),
            VariableType::Enumeration => {
                let items = enumeration_items(variable, md);
                let known = |i: i32| items.is_none_or(|items| items.iter().any(|it| it.value == i));
                if integral && known(x as i32) {
                    Ok(Value::Integer(x as i32))
                } else {
                    Err(bad(expected_item(items, false)))
                }
            }
            VariableType::Boolean if x == 0.0 => Ok(Value::Boolean(false)),
            VariableType::Boolean if x == 1.0 => Ok(Value::Boolean(true)),
            VariableType::Boolean => Err(bad("0 (false) or 1 (true)".into())),
            VariableType::String => Err(bad(
                "text (String variables cannot come from a number)".into()
            )),
        }
    }

    /// The access type of the value.
    pub fn access_type(&self) -> VariableType {
        match self {
            Value::Real(_) => VariableType::Real,
            Value::Integer(_) => VariableType::Integer,
            Value::Boolean(_) => VariableType::Boolean,
            Value::String(_) => VariableType::String,
        }
    }

    /// The value as a number (Boolean as 0/1); `None` for String.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Real(x) => Some(*x),
            Value::Integer(i) => Some(f64::from(*i)),
            Value::Boolean(b) => Some(f64::from(u8::from(*b))),
            Value::String(_) => None,
        }
    }
}

/// Plain text: numbers in their shortest round-trip form (`0.1`, `1e-7`,
/// `NaN`, `inf`), Booleans as `1`/`0` (as CSV readers expect), strings as
/// they are.
impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Real(x) => write!(f, "{x:?}"),
            Value::Integer(i) => write!(f, "{i}"),
            Value::Boolean(b) => write!(f, "{}", u8::from(*b)),
            Value::String(s) => f.write_str(s),
        }
    }
}

/// The items of an Enumeration variable's declared type (`None` when `md`
/// does not declare it).
fn enumeration_items<'a>(
    variable: &ScalarVariable,
    md: &'a ModelDescription,
) -> Option<&'a [EnumerationItem]> {
    let VariableKind::Enumeration(e) = &variable.kind else {
        return None;
    };
    md.type_definitions
        .iter()
        .find(|t| t.name == e.declared_type)
        .and_then(|t| match &t.kind {
            SimpleTypeKind::Enumeration { items, .. } => Some(items.as_slice()),
            _ => None,
        })
}

/// What an Enumeration accepts, its items listed (`1 (red), 2 (green)`);
/// `by_name`: text, which may also name the item.
fn expected_item(items: Option<&[EnumerationItem]>, by_name: bool) -> String {
    match items {
        Some(items) if !items.is_empty() => {
            let listed: Vec<String> = items
                .iter()
                .map(|it| format!("{} ({})", it.value, it.name))
                .collect();
            let what = if by_name {
                "the value or the name of one of its items"
            } else {
                "one of its items"
            };
            format!("{what}: {}", listed.join(", "))
        }
        _ => "an integer or an item name of its enumeration".into(),
    }
}

fn parse_integer(text: &str) -> Option<i32> {
    text.parse::<i32>().ok().or_else(|| {
        // "2.0" is an integer written by a tool that only writes floats.
        let x = text.parse::<f64>().ok()?;
        (x.fract() == 0.0 && x >= f64::from(i32::MIN) && x <= f64::from(i32::MAX))
            .then_some(x as i32)
    })
}

/// Text that is not a value of the variable's type.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("variable '{variable}' is {variable_type}: cannot read `{text}` as {expected}")]
pub struct ValueError {
    /// The variable.
    pub variable: String,
    /// Its type.
    pub variable_type: VariableType,
    /// The text given.
    pub text: String,
    /// What would have been accepted.
    pub expected: String,
}

impl<K: InterfaceKind> Instance<K> {
    /// Sets a variable by name to a typed value (the phase rules apply as
    /// for the typed setters).
    pub fn set_value(&mut self, name: &str, value: &Value) -> Result<(), Fmi2Error> {
        match value {
            Value::Real(x) => self.set_real_by_name(name, *x),
            Value::Integer(i) => self.set_integer_by_name(name, *i),
            Value::Boolean(b) => self.set_boolean_by_name(name, *b),
            Value::String(s) => self.set_string_by_name(name, s),
        }
    }

    /// Reads a variable by name as a typed value.
    pub fn get_value(&mut self, name: &str) -> Result<Value, Fmi2Error> {
        Ok(match self.variable(name)?.variable_type() {
            VariableType::Real => Value::Real(self.get_real_by_name(name)?),
            VariableType::Integer | VariableType::Enumeration => {
                Value::Integer(self.get_integer_by_name(name)?)
            }
            VariableType::Boolean => Value::Boolean(self.get_boolean_by_name(name)?),
            VariableType::String => Value::String(self.get_string_by_name(name)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn md() -> ModelDescription {
        ModelDescription::parse_str(
            r#"<fmiModelDescription fmiVersion="2.0" modelName="m" guid="g">
  <CoSimulation modelIdentifier="m"/>
  <TypeDefinitions><SimpleType name="Color"><Enumeration><Item name="red" value="1"/><Item name="green" value="2"/></Enumeration></SimpleType></TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="r" valueReference="0" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="i" valueReference="0" causality="parameter" variability="fixed"><Integer start="1"/></ScalarVariable>
    <ScalarVariable name="e" valueReference="1" causality="parameter" variability="fixed"><Enumeration declaredType="Color" start="1"/></ScalarVariable>
    <ScalarVariable name="b" valueReference="0" causality="parameter" variability="fixed"><Boolean start="true"/></ScalarVariable>
    <ScalarVariable name="s" valueReference="0" causality="parameter" variability="fixed"><String start="x"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>"#,
        )
        .unwrap()
    }

    fn parse(name: &str, text: &str) -> Result<Value, ValueError> {
        let md = md();
        let v = md
            .model_variables
            .iter()
            .find(|v| v.name == name)
            .unwrap()
            .clone();
        Value::parse(text, &v, &md)
    }

    #[test]
    fn text_is_read_by_the_variable_type() {
        assert_eq!(parse("r", " 2.5e-3 "), Ok(Value::Real(2.5e-3)));
        assert_eq!(parse("i", "-7"), Ok(Value::Integer(-7)));
        assert_eq!(parse("i", "3.0"), Ok(Value::Integer(3)));
        assert_eq!(parse("e", "green"), Ok(Value::Integer(2)));
        assert_eq!(parse("e", "1"), Ok(Value::Integer(1)));
        assert_eq!(parse("b", "false"), Ok(Value::Boolean(false)));
        assert_eq!(parse("b", "1"), Ok(Value::Boolean(true)));
        assert_eq!(parse("s", "a b"), Ok(Value::String("a b".into())));
    }

    #[test]
    fn text_of_the_wrong_type_names_variable_and_expectation() {
        let e = parse("i", "2.5").unwrap_err();
        assert_eq!(
            e.to_string(),
            "variable 'i' is Integer: cannot read `2.5` as an integer"
        );
        assert!(parse("e", "blue")
            .unwrap_err()
            .to_string()
            .contains("name of one of its items: 1 (red), 2 (green)"));
        assert!(parse("b", "yes").is_err());
        assert!(parse("r", "one").is_err());
        assert!(parse("i", "3000000000").is_err());
    }

    #[test]
    fn non_finite_reals_enumeration_values_outside_the_items_and_boolean_2_are_refused() {
        for text in ["nan", "NaN", "inf", "-inf", "1e400"] {
            assert_eq!(
                parse("r", text).unwrap_err().to_string(),
                format!("variable 'r' is Real: cannot read `{text}` as a finite number")
            );
        }
        assert_eq!(
            parse("e", "7").unwrap_err().to_string(),
            "variable 'e' is Enumeration: cannot read `7` as the value or the name of one of its \
             items: 1 (red), 2 (green)"
        );
        assert!(parse("e", "0").is_err());
        assert!(parse("b", "2").is_err());
    }

    #[test]
    fn numbers_from_tables_follow_the_variable_type() {
        let md = md();
        let var = |n: &str| md.model_variables.iter().find(|v| v.name == n).unwrap();
        let from = |x: f64, n: &str| Value::from_number(x, var(n), &md);
        assert_eq!(from(2.0, "i"), Ok(Value::Integer(2)));
        assert!(from(2.5, "i").is_err());
        assert_eq!(from(0.0, "b"), Ok(Value::Boolean(false)));
        assert_eq!(from(1.0, "b"), Ok(Value::Boolean(true)));
        assert!(from(1.0, "s").is_err());
        assert_eq!(from(2.0, "e"), Ok(Value::Integer(2)));
        assert!(from(3.0, "e")
            .unwrap_err()
            .to_string()
            .contains("1 (red), 2 (green)"));
        assert_eq!(
            from(2.0, "b").unwrap_err().to_string(),
            "variable 'b' is Boolean: cannot read `2` as 0 (false) or 1 (true)"
        );
        assert!(from(f64::NAN, "r").is_err());
        assert!(from(f64::INFINITY, "r").is_err());
        assert!(from(f64::NAN, "b").is_err());
    }

    #[test]
    fn display_is_the_csv_text() {
        assert_eq!(Value::Real(0.1).to_string(), "0.1");
        assert_eq!(Value::Real(f64::NAN).to_string(), "NaN");
        assert_eq!(Value::Boolean(true).to_string(), "1");
        assert_eq!(Value::Integer(-3).to_string(), "-3");
    }
}
