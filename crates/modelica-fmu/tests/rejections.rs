//! Every construct the exporter cannot translate faithfully is rejected with
//! a message naming the construct and the `.mo` line.

use modelica_fmu::{load_model, ExportError};

fn error_of(source: &str, class: &str) -> String {
    match load_model(source, "Test.mo", class) {
        Ok(_) => panic!("`{class}` was accepted but should have been rejected"),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "message does not mention {part:?}:\n{message}"
        );
    }
}

const CHILD: &str = "model Child
  parameter Real k = 1 \"gain\";
  input Real v;
  Real x(start = 1, fixed = true);
  output Real y;
equation
  der(x) = -k * x * v;
  y = x;
end Child;
";

#[test]
fn array_of_components_is_rejected_with_its_line() {
    let src = format!(
        "{CHILD}model Top
  Child c[3](k = {{1, 2, 3}});
equation
  c[1].v = 1;
  c[2].v = 1;
  c[3].v = 1;
end Top;
"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(
        &msg,
        &[
            "Test.mo:11:",
            "arrays of components",
            "Child c[3]",
            "c1..c3",
            "scalar components",
        ],
    );
}

#[test]
fn array_variable_is_rejected_with_its_line() {
    let msg = error_of(
        "model A\n  Real x[2];\nequation\n  x = {1, 2};\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:2:", "array variables", "Real x[2]"]);
}

#[test]
fn unsupported_function_is_rejected_with_its_name_and_line() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\nequation\n  der(x) = tan(x) + 1;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:4:", "unsupported function `tan`"]);
}

#[test]
fn algebraic_loop_is_reported_with_variables_and_lines() {
    let msg = error_of(
        "model A\n  Real x;\n  Real y;\n  Real z(start = 0);\nequation\n  x = 2 * y + z;\n  y = x - 1;\n  der(z) = -z;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["algebraic loop between x, y", "Test.mo:6, 7"]);
}

#[test]
fn under_determined_model_names_the_undefined_variable_and_its_declaration() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Real y;\n  Real z;\nequation\n  der(x) = y - x;\n  y = 2;\nend A;\n",
        "A",
    );
    assert_mentions(
        &msg,
        &["under-determined", "no equation defines `z`", "line 4"],
    );
}

#[test]
fn over_determined_model_names_the_counts_and_the_extra_equation() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Real y;\nequation\n  der(x) = y - x;\n  y = 2;\n  y = 3;\nend A;\n",
        "A",
    );
    assert_mentions(
        &msg,
        &[
            "over-determined",
            "3 equations for 2 unknowns",
            "extra equation at line 7",
        ],
    );
}

#[test]
fn equation_that_defines_no_unknown_is_over_determined() {
    // `x` is a state: `x = 1` cannot define it.
    let msg = error_of(
        "model A\n  Real x(start = 0);\nequation\n  der(x) = -x;\n  x = 1;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["over-determined", "extra equation at line 5"]);
}

#[test]
fn second_derivative_equation_for_a_state_is_over_determined() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\nequation\n  der(x) = -x;\n  2 * der(x) = 1;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["over-determined", "line 5", "der(x)"]);
}

#[test]
fn binding_modifier_on_a_component_input_is_rejected() {
    let src = format!(
        "{CHILD}model Top
  Real u = 2;
  Child c(v = u, k = 3);
end Top;
"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(
        &msg,
        &[
            "Test.mo:12:",
            "binding modifier on the input `v`",
            "`c.v = u;`",
        ],
    );
}

#[test]
fn nested_modifier_that_rumoca_drops_is_rejected() {
    let src = format!(
        "{CHILD}model Top
  Child c(x(start = 4));
equation
  c.v = 1;
end Top;
"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(&msg, &["Test.mo:11:", "nested modifier `x(start = 4)`"]);
}

#[test]
fn modifier_on_extends_that_rumoca_drops_is_rejected() {
    let src = format!(
        "{CHILD}model Top
  extends Child(k = 5);
equation
  v = 1;
end Top;
"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(&msg, &["Test.mo:11:", "extends Child"]);
}

#[test]
fn if_equation_is_rejected_with_a_hint_to_use_an_if_expression() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Real y;\nequation\n  der(x) = y;\n  if x > 1 then\n    y = 1;\n  else\n    y = 2;\n  end if;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:6:", "if-equations", "if c then a else b"]);
}

#[test]
fn initial_equation_is_rejected() {
    let msg = error_of(
        "model A\n  Real x;\nequation\n  der(x) = -x;\ninitial equation\n  x = 1;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:6:", "initial equations"]);
}

#[test]
fn reinit_is_rejected() {
    let msg = error_of(
        "model A\n  Real x(start = 1);\nequation\n  der(x) = -1;\n  when x < 0 then\n    reinit(x, 1);\n  end when;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["reinit"]);
}

#[test]
fn variable_assigned_in_two_when_equations_is_rejected() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Boolean b(start = false);\nequation\n  der(x) = 1;\n  when x > 1 then\n    b = true;\n  end when;\n  when x > 2 then\n    b = false;\n  end when;\nend A;\n",
        "A",
    );
    assert_mentions(
        &msg,
        &[
            "over-determined",
            "`b` is assigned in two when-equations (lines 6, 9)",
        ],
    );
}

#[test]
fn implicit_equation_is_rejected_as_not_explicitly_solvable() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Real y;\nequation\n  der(x) = y;\n  x * y = 1;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:6:", "cannot solve", "x * y = 1"]);
}

#[test]
fn der_inside_an_expression_is_rejected() {
    let msg = error_of(
        "model A\n  Real x(start = 0);\n  Real y;\nequation\n  der(x) = 1;\n  y = 1 + der(x);\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:6:", "der("]);
}

#[test]
fn parameter_without_value_is_rejected() {
    let msg = error_of(
        "model A\n  parameter Real k;\n  Real x(start = 0);\nequation\n  der(x) = -k * x;\nend A;\n",
        "A",
    );
    assert_mentions(&msg, &["Test.mo:2:", "parameter `k` has no value"]);
}

#[test]
fn unknown_class_lists_the_classes_of_the_file() {
    let err = load_model(CHILD, "Test.mo", "Nope").unwrap_err();
    assert!(matches!(err, ExportError::ClassNotFound { .. }), "{err}");
    assert_mentions(&err.to_string(), &["no class `Nope`", "Child"]);
}

#[test]
fn syntax_error_names_the_file() {
    let err = load_model("model A\n  Real x\nend A;\n", "Test.mo", "A").unwrap_err();
    assert!(matches!(err, ExportError::Syntax { .. }), "{err}");
    assert_mentions(&err.to_string(), &["Test.mo", "syntax error"]);
}

#[test]
fn non_literal_parameter_modifier_is_rejected_because_rumoca_freezes_it() {
    let src = format!(
        "{CHILD}model Top
  parameter Real kk = 5;
  Child c(k = kk);
equation
  c.v = 1;
end Top;
"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(&msg, &["Test.mo:12:", "`k = kk`", "not a literal"]);
}
