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

/// `CHILD`, then a model `Top` with `body` (declarations and equations).
fn top(body: &str) -> String {
    format!("{CHILD}model Top\n{body}end Top;\n")
}

fn error_with(source: &str, class: &str, params: &[(&str, i64)]) -> String {
    let p: modelica_fmu::StructuralParameters =
        params.iter().map(|(n, v)| (n.to_string(), *v)).collect();
    match modelica_fmu::load_model_with(source, "Test.mo", class, &p) {
        Ok(_) => panic!("`{class}` was accepted with {params:?} but should have been rejected"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn array_of_components_inside_a_component_class_is_rejected_with_its_line() {
    let src = format!(
        "{CHILD}model Group\n  Child c[2];\nequation\n  c[1].v = 1;\n  c[2].v = 1;\nend Group;\nmodel Top\n  Group g;\nend Top;\n"
    );
    let msg = error_of(&src, "Top");
    assert_mentions(
        &msg,
        &[
            "Test.mo:11:",
            "arrays of components",
            "Child c[2]",
            "inside the component class `Group`",
            "only in the exported class",
        ],
    );
}

#[test]
fn for_equation_and_sum_inside_a_component_class_are_rejected() {
    let group = |eq: &str| {
        format!("{CHILD}model Group\n  Child a;\n  Child b;\n  Real s;\nequation\n  {eq}\n  a.v = 1;\n  b.v = 1;\nend Group;\nmodel Top\n  Group g;\nend Top;\n")
    };
    let msg = error_of(&group("for i in 1:2 loop\n  end for;\n  s = 0;"), "Top");
    assert_mentions(
        &msg,
        &[
            "Test.mo:15:",
            "for-equations inside the component class `Group`",
        ],
    );
    let msg = error_of(&group("s = sum(a.y, b.y);"), "Top");
    assert_mentions(
        &msg,
        &["Test.mo:15:", "`sum` inside the component class `Group`"],
    );
}

#[test]
fn scalar_modifier_on_an_array_without_each_is_rejected() {
    let msg = error_of(
        &top("  Child c[3](k = 2);\nequation\n  for i in 1:3 loop\n    c[i].v = 1;\n  end for;\n"),
        "Top",
    );
    assert_mentions(
        &msg,
        &[
            "Test.mo:11:",
            "modifier `k = ...` of `Child c[3]`",
            "needs `each`",
            "each k = 2",
        ],
    );
}

#[test]
fn array_modifier_of_the_wrong_length_or_type_is_rejected() {
    let eqs = "equation\n  for i in 1:3 loop\n    c[i].v = 1;\n  end for;\n";
    let msg = error_of(&top(&format!("  Child c[3](k = {{1, 2}});\n{eqs}")), "Top");
    assert_mentions(&msg, &["Test.mo:11:", "has 2 values for 3 elements"]);
    let msg = error_of(
        &top(&format!("  Child c[3](k = {{true for i in 1:3}});\n{eqs}")),
        "Top",
    );
    assert_mentions(
        &msg,
        &[
            "Test.mo:11:",
            "element 1 is the Boolean value true",
            "`k` is a Real",
        ],
    );
    let msg = error_of(
        &top(&format!("  Child c[3](kk = {{1, 2, 3}});\n{eqs}")),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:11:", "`Child` has no member `kk`"]);
    let msg = error_of(
        &top(&format!(
            "  parameter Real q = 2;\n  Child c[3](each k = q);\n{eqs}"
        )),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:12:", "`q` is not known at export time"]);
    let msg = error_of(
        &top(&format!(
            "  Child c[3](k = {{i * j for i in 1:3, j in 1:2}});\n{eqs}"
        )),
        "Top",
    );
    assert_mentions(
        &msg,
        &["Test.mo:11:", "a comprehension over one index is supported"],
    );
}

#[test]
fn index_out_of_range_and_bare_array_references_are_rejected() {
    let msg = error_of(
        &top("  Child c[3];\nequation\n  for i in 1:4 loop\n    c[i].v = 1;\n  end for;\n"),
        "Top",
    );
    assert_mentions(
        &msg,
        &["Test.mo:14:", "`c[i].v`: index 4 is out of range 1..3"],
    );
    let msg = error_of(
        &top("  Child c[2];\n  Real z;\nequation\n  c[1].v = 1;\n  c[2].v = 1;\n  z = c.y;\n"),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:16:", "`c.y` is an array", "sum(c.y)"]);
    let msg = error_of(
        &top(
            "  Child c[2];\n  Real z;\nequation\n  c[1].v = 1;\n  c[2].v = 1;\n  z = c[1, 1].y;\n",
        ),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:16:", "exactly one index"]);
}

#[test]
fn unsupported_reductions_over_arrays_are_rejected() {
    for (expr, line) in [
        ("sum(2 * c.y)", 16),
        ("sum(c[1].y)", 16),
        ("sum(c[i].y for i in 1:2)", 16),
    ] {
        let src = top(&format!(
            "  Child c[2];\n  Real z;\nequation\n  c[1].v = 1;\n  c[2].v = 1;\n  z = {expr};\n"
        ));
        let msg = error_of(&src, "Top");
        assert_mentions(&msg, &[&format!("Test.mo:{line}:"), "only `sum(a.x)`"]);
    }
    let msg = error_of(
        &top("  Child c[2];\n  Real z;\nequation\n  c[1].v = 1;\n  c[2].v = 1;\n  z = max(c.y);\n"),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:16:", "`c.y` is an array"]);
}

#[test]
fn array_sizes_must_be_one_dimensional_constant_and_sane() {
    let msg = error_of(&top("  Child c[2, 2];\n"), "Top");
    assert_mentions(
        &msg,
        &["Test.mo:11:", "only one-dimensional arrays of components"],
    );
    let msg = error_of(&top("  parameter Real m = 2;\n  Child c[m];\n"), "Top");
    assert_mentions(&msg, &["Test.mo:12:", "`m` is not known at export time"]);
    let msg = error_of(&top("  parameter Integer n = 2;\n  Child c[n];\n"), "Top");
    assert!(!msg.contains("elements"), "a valid size: {msg}");
    for (n, what) in [
        (0, "has 0 elements"),
        (1_000_000_000, "has 1000000000 elements"),
    ] {
        let msg = error_with(
            &top("  parameter Integer n = 2;\n  Child c[n];\n"),
            "Top",
            &[("n", n)],
        );
        assert_mentions(&msg, &["Test.mo:12:", what, "between 1 and 100000"]);
    }
    let msg = error_of(
        &top("  parameter Integer n = n + 1;\n  Child c[n];\n"),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:11:", "depends on itself"]);
}

#[test]
fn for_ranges_must_be_constant_and_sane() {
    let msg = error_of(&top("  parameter Real m = 2;\n  Child c[2];\nequation\n  for i in 1:m loop\n    c[i].v = 1;\n  end for;\n"), "Top");
    assert_mentions(&msg, &["Test.mo:14:", "`m` is not known at export time"]);
    let msg = error_of(
        &top("  Child c[2];\nequation\n  for i in 1:0:2 loop\n    c[i].v = 1;\n  end for;\n"),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:13:", "step 0"]);
    let msg = error_of(
        &top(
            "  Child c[2];\nequation\n  for i in 1:10000000000 loop\n    c[1].v = 1;\n  end for;\n",
        ),
        "Top",
    );
    assert_mentions(&msg, &["Test.mo:13:", "at most 100000"]);
}

#[test]
fn connect_to_an_array_of_components_is_rejected() {
    let msg = error_of(
        &top("  Child c[2];\n  Child d;\nequation\n  connect(c[1].y, d.v);\n"),
        "Top",
    );
    assert_mentions(
        &msg,
        &["Test.mo:14:", "connections to arrays of components"],
    );
}

#[test]
fn unknown_or_non_structural_export_parameters_are_rejected() {
    let src = top("  parameter Integer n = 2;\n  parameter Integer other = 1;\n  Child c[n];\nequation\n  for i in 1:n loop\n    c[i].v = other;\n  end for;\n");
    let msg = error_with(&src, "Top", &[("m", 3)]);
    assert_mentions(
        &msg,
        &[
            "`Top` has no structural parameter `m`",
            "structural parameters: n",
        ],
    );
    let msg = error_with(&src, "Top", &[("other", 3)]);
    assert_mentions(
        &msg,
        &[
            "`other` is not a structural parameter",
            "set it when simulating",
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
fn sample_and_delay_are_rejected_pointing_to_time_events_with_when() {
    // A tap changer written with `sample()` or `delay()`: the exporter
    // supports neither, so it refuses clearly (naming the construct and the
    // line) rather than emitting a wrong FMU, and points to the form it
    // does support (`when time >= t_next`, as in TCLGrid.TapFeeder).
    for (call, construct) in [
        ("sample(0, tap_delay)", "`sample`"),
        ("delay(v_set, tap_delay) > pre(v) + tap_step / 2", "`delay`"),
    ] {
        let src = format!(
            "model A\n  parameter Real tap_step = 0.0125;\n  parameter Real tap_delay = 2;\n  input Real v_set;\n  discrete Real v(start = 1, fixed = true);\nequation\n  when {call} then\n    v = pre(v) + tap_step;\n  end when;\nend A;\n"
        );
        let msg = error_of(&src, "A");
        assert_mentions(
            &msg,
            &[
                "Test.mo:7:",
                construct,
                "time >= t_next",
                "TCLGrid.TapFeeder",
            ],
        );
    }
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
fn errors_from_rumoca_carry_no_terminal_escapes() {
    // rumoca colours parts of its syntax errors unconditionally
    let err = load_model("model A\n  Real x\nend A;\n", "Test.mo", "A").unwrap_err();
    let msg = err.to_string();
    assert!(!msg.contains('\u{1b}'), "{msg:?}");
    assert_mentions(&msg, &["Modelica syntax"]);
}

#[test]
fn a_class_that_extends_itself_is_rejected_with_its_line() {
    let msg = error_of(
        "model Rec\n  extends Rec;\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend Rec;\n",
        "Rec",
    );
    assert_mentions(&msg, &["Test.mo:2:", "class `Rec` extends itself"]);
}

#[test]
fn cyclic_inheritance_is_rejected_naming_the_classes() {
    let src = "model A\n  extends B;\nend A;\nmodel B\n  extends A;\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend B;\n";
    let msg = error_of(src, "A");
    assert_mentions(
        &msg,
        &[
            "Test.mo:5:",
            "cyclic inheritance: `A` extends `B` extends `A`",
        ],
    );
    // also through the class of a component, inside a package
    let src = "package P\n  model C\n    extends D;\n  end C;\n  model D\n    extends C;\n  end D;\n  model Top\n    C c;\n    Real x(start = 1, fixed = true);\n  equation\n    der(x) = -x;\n  end Top;\nend P;\n";
    let msg = error_of(src, "P.Top");
    assert_mentions(&msg, &["Test.mo:6:", "`P.C` extends `P.D` extends `P.C`"]);
    // a diamond is no cycle
    let src = format!(
        "{CHILD}model L\n  extends Child;\nend L;\nmodel R\n  extends Child;\nend R;\nmodel Top\n  L l;\n  R r;\nequation\n  l.v = 1;\n  r.v = 1;\nend Top;\n"
    );
    load_model(&src, "Test.mo", "Top").unwrap();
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
