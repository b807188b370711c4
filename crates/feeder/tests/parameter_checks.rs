//! The native feeder's physical checks of an environment file's values
//! (agent's `parameter_check` on `Simulator::check_parameters`): the key,
//! the variable and the value are named.

use agent::{Env, EnvSpec};
use tcl_model::NativeFeeder;

fn spec(extra: &str) -> EnvSpec {
    EnvSpec::from_toml(&format!(
        "simulator = \"native-feeder\"\n[time]\nstep = 1.0\nsteps = 2\n[[action]]\nvariable = \"k_in\"\nvalues = [0.0]\n[episode]\nreward = \"1\"\n{extra}"
    ))
    .unwrap()
}

fn refused(n: usize, extra: &str) -> String {
    Env::from_spec(NativeFeeder::new(n), &spec(extra))
        .err()
        .unwrap_or_else(|| panic!("accepted: {extra}"))
        .to_string()
}

#[test]
fn parameters_without_physical_sense_name_the_key_the_variable_and_the_value() {
    let e = refused(20, "[parameters]\n\"tcl*.C\" = -1.0\n");
    assert!(
        e.contains("parameters.\"tcl*.C\" = -1") && e.contains("`tcl[1].C`"),
        "{e}"
    );
    let e = refused(200, "[parameters]\n\"tcl[150].C\" = -2.0\n");
    assert!(e.contains("`tcl[150].C`") && e.contains("-2"), "{e}");
    // pairs: the key that moved one edge past the other is named
    let e = refused(20, "[parameters]\n\"tcl[3].theta_min\" = 21.0\n");
    assert!(
        e.contains("parameters.\"tcl[3].theta_min\" = 21")
            && e.contains("tcl[3].theta_max")
            && e.contains("tcl[3].theta_min = 21"),
        "{e}"
    );
    let e = refused(20, "[parameters]\nv_min = 1.2\n");
    assert!(
        e.contains("parameters.\"v_min\" = 1.2") && e.contains("v_max"),
        "{e}"
    );
    let e = refused(20, "[parameters]\nP_ref_height = -1.2\n");
    assert!(
        e.contains("`P_ref_height`") && e.contains("negative"),
        "{e}"
    );
    // values that make sense together pass, in any key order
    Env::from_spec(
        NativeFeeder::new(20),
        &spec("[parameters]\n\"tcl*.theta_min\" = 22.0\n\"tcl*.theta_max\" = 23.0\n"),
    )
    .unwrap();
}

#[test]
fn a_range_reaching_unphysical_values_is_refused_with_its_bound() {
    let e = refused(20, "[randomize]\n\"tcl*.C\" = { uniform = [-1.0, 2.0] }\n");
    assert!(
        e.contains("randomize.\"tcl*.C\"")
            && e.contains("the lower bound -1")
            && e.contains("`tcl[1].C`"),
        "{e}"
    );
    let e = refused(20, "[randomize]\n\"tcl*.u\" = { uniform = [0.0, 2.0] }\n");
    assert!(e.contains("the upper bound 2"), "{e}");
    let e = refused(20, "[randomize]\nv_max = { choice = [1.1, 0.5] }\n");
    assert!(e.contains("the choice 0.5"), "{e}");
    Env::from_spec(
        NativeFeeder::new(20),
        &spec("[randomize]\n\"tcl*.C\" = { uniform = [1.0, 2.0] }\n"),
    )
    .unwrap();
}
