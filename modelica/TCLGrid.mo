within ;
package TCLGrid "Feeder of n thermostatically controlled loads (TCLs) with a voltage controller"
  // Physics: docs/model.md sections 1-2 (Lukianykhin & Bogodorova, Asian
  // Modelica Conference 2020). Choices that are ours, not the paper's, are
  // marked "our choice" (see modelica/README.md).

  model TCL "One thermostatically controlled load with a hysteresis thermostat (as published: on raises theta)"
    parameter Real R(unit = "degC/kW") = 200 "Thermal resistance";
    parameter Real C(unit = "kJ/degC") = 2.0 "Thermal capacitance (R*C is a time constant in s)";
    parameter Real g0(unit = "1") = 0.14 "Conductance: power in p.u. at v = 1 p.u. when on";
    parameter Real theta_a(unit = "degC") = 32 "Ambient temperature";
    parameter Real theta_min(unit = "degC") = 19.75 "Lower edge of the thermostat dead band";
    parameter Real theta_max(unit = "degC") = 20.25 "Upper edge of the thermostat dead band";
    parameter Real u(unit = "1") = 0 "Stochastic component in [0, 1] (0 = deterministic case)";
    parameter Real range(unit = "kJ/degC") = 4.5 "Width of the capacitance range [C, C + range]";
    parameter Real theta_start(unit = "degC") = 20 "Initial temperature";
    parameter Boolean on_start = true "Initial switch state (true = on)";
    input Real v(unit = "1") "Bus voltage, p.u.";
    Real theta(unit = "degC", start = theta_start, fixed = true) "Indoor temperature";
    Boolean on(start = on_start, fixed = true) "Switch state (true = on)";
    output Real P(unit = "1") "Power drawn, p.u.";
  equation
    P = if on then g0 * v ^ 2 else 0;
    der(theta) = (-theta_a + theta + R * P) / (R * C + R * u * range);
    when theta < theta_min then
      on = true;
    elsewhen theta > theta_max then
      on = false;
    end when;
  end TCL;

  model Feeder "n TCLs on one bus, with a tap-changer-like proportional voltage controller"
    parameter Integer n = 20 "Number of TCLs (the paper's 20; structural: fixed at export, e.g. tclrl export --param n=200)";
    input Real k_in(unit = "1", start = 0) "Controller gain k, set by the agent at every control step";
    parameter Real P_ref_height(unit = "1") = 0.06 * n "Reference power after t_ref_step, p.u. (our choice: 0.06 per TCL, the paper's 1.2 for 20)";
    parameter Real P_ref_step(unit = "1") = 0 "Extra reference power before t_ref_step, p.u.";
    parameter Real t_ref_step(unit = "s") = 100 "Time of the reference step (our choice: middle of the episode)";
    parameter Real v_min(unit = "1") = 0.9 "Lower voltage limit, p.u.";
    parameter Real v_max(unit = "1") = 1.1 "Upper voltage limit, p.u.";
    parameter Real T_v(unit = "s") = 0.5 "Time constant of the voltage regulation";
    // Capacitances: the paper's 20 values 2.0, 2.2286, ..., 6.3429 are
    // 2.0 + (i - 1) * 1.6/7 rounded to 4 decimals. For any n (our choice):
    // the same range [2.0, 2.0 + 19 * 1.6/7] spread evenly over the n TCLs,
    // rounded the same way (n = 1: C = 2.0).
    // Initial state (our choice; the paper starts TCLs 1-10 on and 11-20
    // off and gives no temperatures): the first m = ceil(n/2) TCLs start on,
    // the others off; TCL i starts at the (mod(i - 1, m) + 1)-th of m evenly
    // spaced points inside the dead band [19.75, 20.25].
    TCL tcl[n](
      C = {floor(1e4 * (2.0 + 1.6 / 7 * 19 * (i - 1) / max(n - 1, 1)) + 0.5) / 1e4 for i in 1:n},
      theta_start = {19.75 + (mod(i - 1, div(n + 1, 2)) + 0.5) / div(n + 1, 2) * 0.5 for i in 1:n},
      on_start = {i <= div(n + 1, 2) for i in 1:n}) "The TCLs";
    output Real P_total(unit = "1") "Aggregate power of all TCLs (APL), p.u.";
    output Real P_ref(unit = "1") "Reference power (RPL), p.u.";
    output Real v(unit = "1", start = 1, fixed = true) "Bus voltage, p.u.";
    Real v_set(unit = "1") "Voltage set point of the controller, p.u.";
  equation
    for i in 1:n loop
      tcl[i].v = v;
    end for;
    P_total = sum(tcl.P);
    P_ref = P_ref_height + (if time < t_ref_step then P_ref_step else 0);
    v_set = min(v_max, max(v_min, 1 + k_in * (P_ref - P_total)));
    T_v * der(v) = v_set - v;
    annotation(experiment(StartTime = 0, StopTime = 200));
  end Feeder;

  model TapFeeder "Feeder with a tap changer (discrete voltage steps after a delay) in place of the lag (our choice, a variant)"
    // The same feeder as TCLGrid.Feeder (TCLs, reference, set point), but
    // the bus voltage is on the taps v = 1 + j * tap_step within
    // [v_min, v_max]: while the tap nearest to v_set lies above (below) the
    // present one, a timer runs, and after tap_delay seconds the tap moves
    // one step towards it; each further step needs another delay; the
    // timer restarts when the direction changes or the target is reached
    // (docs/model.md, "Tap changer"; the native model's tap_step/tap_delay).
    // A model of its own, not an option of Feeder: there v is a state of the
    // lag and stays bit-identical to the results before the tap changer.
    // Needs tap_step > 0, tap_delay > 0 and v_min <= 1 <= v_max.
    parameter Integer n = 20 "Number of TCLs (structural: fixed at export, e.g. tclrl export --param n=200)";
    input Real k_in(unit = "1", start = 0) "Controller gain k, set by the agent at every control step";
    parameter Real P_ref_height(unit = "1") = 0.06 * n "Reference power after t_ref_step, p.u. (our choice: 0.06 per TCL, the paper's 1.2 for 20)";
    parameter Real P_ref_step(unit = "1") = 0 "Extra reference power before t_ref_step, p.u.";
    parameter Real t_ref_step(unit = "s") = 100 "Time of the reference step (our choice: middle of the episode)";
    parameter Real v_min(unit = "1") = 0.9 "Lower voltage limit, p.u.";
    parameter Real v_max(unit = "1") = 1.1 "Upper voltage limit, p.u.";
    parameter Real T_v(unit = "s") = 0.5 "Time constant of the lag of TCLGrid.Feeder; not used here (the same parameters as the native model)";
    parameter Real tap_step(unit = "1") = 0.0125 "Voltage step of one tap, p.u. (> 0)";
    parameter Real tap_delay(unit = "s") = 2 "Time the target must stay on one side before the tap moves, s (> 0)";
    TCL tcl[n](
      C = {floor(1e4 * (2.0 + 1.6 / 7 * 19 * (i - 1) / max(n - 1, 1)) + 0.5) / 1e4 for i in 1:n},
      theta_start = {19.75 + (mod(i - 1, div(n + 1, 2)) + 0.5) / div(n + 1, 2) * 0.5 for i in 1:n},
      on_start = {i <= div(n + 1, 2) for i in 1:n}) "The TCLs (as in TCLGrid.Feeder)";
    output Real P_total(unit = "1") "Aggregate power of all TCLs (APL), p.u.";
    output Real P_ref(unit = "1") "Reference power (RPL), p.u.";
    output Real v(unit = "1") "Bus voltage, p.u.: the present tap";
    Real v_set(unit = "1") "Voltage set point of the controller, p.u.";
    discrete Real j(start = 0, fixed = true) "Present tap (v = 1 + j * tap_step)";
    discrete Real t_up(start = tap_delay, fixed = true) "Time of the next step up while the target lies above, s";
    discrete Real t_down(start = tap_delay, fixed = true) "Time of the next step down while the target lies below, s";
  equation
    for i in 1:n loop
      tcl[i].v = v;
    end for;
    P_total = sum(tcl.P);
    P_ref = P_ref_height + (if time < t_ref_step then P_ref_step else 0);
    v_set = min(v_max, max(v_min, 1 + k_in * (P_ref - P_total)));
    v = 1 + j * tap_step;
    // "up": the tap nearest to v_set is above j (and there is a tap above
    // j within v_max); "down" likewise. The first branch of each pair
    // starts the timer when its direction begins, the second moves the tap
    // when the timer has run out while the direction held.
    when (v_set - 1) / tap_step > j + 0.5 and j + 1 <= (v_max - 1) / tap_step + 1e-9 then
      j = pre(j);
      t_up = time + tap_delay;
      t_down = pre(t_down);
    elsewhen (v_set - 1) / tap_step > j + 0.5 and j + 1 <= (v_max - 1) / tap_step + 1e-9 and time >= pre(t_up) then
      j = pre(j) + 1;
      t_up = time + tap_delay;
      t_down = pre(t_down);
    elsewhen (v_set - 1) / tap_step < j - 0.5 and j - 1 >= (v_min - 1) / tap_step - 1e-9 then
      j = pre(j);
      t_up = pre(t_up);
      t_down = time + tap_delay;
    elsewhen (v_set - 1) / tap_step < j - 0.5 and j - 1 >= (v_min - 1) / tap_step - 1e-9 and time >= pre(t_down) then
      j = pre(j) - 1;
      t_up = pre(t_up);
      t_down = time + tap_delay;
    end when;
    annotation(experiment(StartTime = 0, StopTime = 200));
  end TapFeeder;
end TCLGrid;
