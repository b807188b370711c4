within ;
model CartPole "Cart-pole: a uniform pole hinged on a cart that moves along x"
  // Written for tclrl from the textbook cart-pole equations (Lagrangian of
  // a cart of mass m_cart and a uniform rod of mass m_pole and length
  // `length` hinged on it, no friction). The angle theta is measured from
  // the positive x axis, so pi/2 is upright, as in ModelicaGym's cart-pole:
  // its interface (input f; outputs x, x_dot, theta, theta_dot; parameters
  // m_cart, m_pole, theta_0, theta_dot_0) is the same, so an FMU of
  // ModelicaGym's model can be swapped in.
  //
  // With l = length / 2 (hinge to centre of mass) and the rod's inertia
  // m_pole l^2 / 3 about its centre:
  //   (m_cart + m_pole) x'' - m_pole l (sin(theta) theta'' + cos(theta) theta'^2) = f
  //   (4/3) l theta'' = sin(theta) x'' - g cos(theta)
  // solved for the two accelerations below.
  parameter Real m_cart(unit = "kg") = 10 "Mass of the cart";
  parameter Real m_pole(unit = "kg") = 1 "Mass of the pole";
  parameter Real length(unit = "m") = 2 "Length of the pole (uniform rod, hinged at one end)";
  parameter Real g(unit = "m/s2") = 9.81 "Gravitational acceleration";
  parameter Real theta_0(unit = "rad") = 1.4835298641951802 "Initial angle from the positive x axis (85 deg; pi/2 is upright)";
  parameter Real theta_dot_0(unit = "rad/s") = 0 "Initial angular velocity";
  parameter Real x_0(unit = "m") = 0 "Initial cart position";
  parameter Real x_dot_0(unit = "m/s") = 0 "Initial cart velocity";
  input Real f(unit = "N", start = 0) "Horizontal force on the cart";
  output Real x(unit = "m", start = x_0, fixed = true) "Cart position";
  output Real x_dot(unit = "m/s", start = x_dot_0, fixed = true) "Cart velocity";
  output Real theta(unit = "rad", start = theta_0, fixed = true) "Pole angle from the positive x axis";
  output Real theta_dot(unit = "rad/s", start = theta_dot_0, fixed = true) "Pole angular velocity";
  Real x_ddot(unit = "m/s2") "Cart acceleration";
  Real theta_ddot(unit = "rad/s2") "Pole angular acceleration";
equation
  der(x) = x_dot;
  der(x_dot) = x_ddot;
  der(theta) = theta_dot;
  der(theta_dot) = theta_ddot;
  x_ddot = (f + m_pole * (length / 2) * theta_dot ^ 2 * cos(theta) - 0.75 * m_pole * g * sin(theta) * cos(theta)) / (m_cart + m_pole - 0.75 * m_pole * sin(theta) ^ 2);
  theta_ddot = 0.75 / (length / 2) * (sin(theta) * x_ddot - g * cos(theta));
  annotation(experiment(StartTime = 0, StopTime = 25));
end CartPole;
