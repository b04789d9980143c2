mecano: 1
title: One bay of a three-longeron deployable truss, unlock then retraction (Cardona & Geradin 1988, 8.3)
# One bay of the three-longeron deployable truss of Cardona & Geradin (1988), section 8.3
# (SI units: N, m, kg). Generated geometry, all coordinates exact to 12 digits.
#
# Geometry: batten triangles B (lower, z = 0, the symmetry plane of the paper's two-bay
# module) and A (upper, z = 1): equilateral, side 1 m, corners B1 (0,0,0), B2 (1,0,0),
# B3 (0.5, 0.866, 0), A_i above B_i. Bay height 1 m = longeron length; diagonal of face i
# (corners i, i+1) from B_(i+1) to A_i, length 1.414214 m, split in two halves at a mid-hinge.
#
# Members (aluminium, E = 70 GPa, nu = 0.33, rho = 2700):
#   battens    tube 25 x 1.5 mm, 3 elements each, 6 battens (18 elements)
#   longerons  tube 20 x 1.5 mm (EI = 263 N m^2, GJ = 198 N m^2), 5 elements each (15)
#   diagonals  tube 12 x 1.0 mm, two halves of 3 elements each (18)       -> 51 elements
# Hinge bodies: 6 rigid bodies (0.2 kg) carried by the corner nodes B_i, A_i. The battens
# are beams welded to them (a batten beam's end IS the body's node): the battens' bending
# and twisting, which the paper says is significant during deployment, stays in the model,
# which a single rigid batten triangle with attached corners would remove. The hinge
# bodies have no offsets: every hinge sits at its corner point.
# Hinges (15): each longeron and each diagonal half has its own end nodes (shared nodes
# would weld them).
#   longeron i: at B_i about the outward normal of face i, at A_i about the outward normal
#     of face i-1: the longeron then lies flat along batten B_i B_(i+1) (in the lower body)
#     and along A_i A_(i-1) (in the upper one) at full retraction, where the upper
#     triangle has turned by 120 deg about z;
#   diagonal i: at B_(i+1), mid-span and A_i, all three about a_i = d_i x (inward normal),
#     so the diagonal folds in the plane normal to its face.
# No hinge combination is a rigid mechanism over the whole retraction (the paper: "
# significant bending and twisting may occur during deployment"): the beams take the
# misfit, so no constraint is redundant (the program drops none).
#
# Supports (symmetry plane at triangle B): z, rx, ry of B1, B2, B3; x, y of B1 and y of B2
# remove the in-plane rigid motion.
# Imposed motions (6 constraints; the paper has 7): the paper imposes equal vertical
# positions of A1, A2, A3 plus the vertical motion; that equality constraint does not exist
# here, so the vertical displacement of each upper corner is imposed with the same function
# `lower` (3 node motions). The mid-hinges ML_i are driven along a fixed direction e_i in
# the fold plane, e_i = cos(60 deg) (inward normal) - sin(60 deg) d_i, by tables unlock_i:
# the projection on e_i of a rigid fold of psi(t) of the lower half about a_i. Driving
# along the inward normal alone becomes singular when the half turns normal to the face
# (psi -> 90 deg; with that drive the run stopped at t = 1.943); along e_i the projection
# stays monotonic up to psi = 150 deg.
#
# Analysis (static = kinematic with elastic misfit), 10 + 70 = 80 increments:
#   t in [0, 1]  unlock: the upper corners are held, the mid-hinges fold the diagonals by
#                psi = 1.50 deg (0.0185 m normal to the diagonal); the diagonals are stretched by the
#                resulting span change (prestress: diagonal axial force 8.5 N at t = 1);
#   t in [1, 2]  retraction: the upper triangle's rotation phi grows linearly to
#                phif = 119.012 deg and the corners follow h = sqrt(1 - 4/3 sin^2(phi/2))
#                (rigid longerons, 3-fold symmetry), from 1 m to 0.1 m (90 % retraction);
#                psi(t) = sqrt(psi_u^2 + psi_kin^2), psi_kin from the rigid kinematics.
# Going on to h = 0.05 or 0.02 m the run stops at t = 1.9987 / 1.9973 (increment halved 10
# times without progress), so the deck ends at h = 0.10 m.
#
# The longeron moments peak mid-retraction (about 170 N m bending, 390 N m torsion with
# these sections: an elastic model, the stresses exceed aluminium's yield; a real design
# frees the misfit with offset hinge bodies). tests/verification/test_deployable_truss.py
# checks the run.

materials:
  aluminium: {E: 70.0e9, nu: 0.33, density: 2700}

sections:
  batten: {material: aluminium, tube: {outer_diameter: 0.025, thickness: 0.0015}}
  longeron: {material: aluminium, tube: {outer_diameter: 0.020, thickness: 0.0015}}
  diagonal: {material: aluminium, tube: {outer_diameter: 0.012, thickness: 0.001}}

nodes:
  B1: [0, 0, 0]      # lower corner: hinge body B1
  B2: [1, 0, 0]      # lower corner: hinge body B2
  B3: [0.5, 0.866025403784, 0]      # lower corner: hinge body B3
  A1: [0, 0, 1]      # upper corner: hinge body A1
  A2: [1, 0, 1]      # upper corner: hinge body A2
  A3: [0.5, 0.866025403784, 1]      # upper corner: hinge body A3
  LB1: [0, 0, 0]     # longeron 1, lower end (hinged to B1)
  LA1: [0, 0, 1]     # longeron 1, upper end (hinged to A1)
  LB2: [1, 0, 0]     # longeron 2, lower end (hinged to B2)
  LA2: [1, 0, 1]     # longeron 2, upper end (hinged to A2)
  LB3: [0.5, 0.866025403784, 0]     # longeron 3, lower end (hinged to B3)
  LA3: [0.5, 0.866025403784, 1]     # longeron 3, upper end (hinged to A3)
  DB1: [1, 0, 0]     # diagonal 1 (face B1B2), lower end (hinged to B2)
  ML1: [0.5, 0, 0.5]    # diagonal 1, lower half at the mid-hinge
  MU1: [0.5, 0, 0.5]    # diagonal 1, upper half at the mid-hinge
  DA1: [0, 0, 1]     # diagonal 1, upper end (hinged to A1)
  DB2: [0.5, 0.866025403784, 0]     # diagonal 2 (face B2B3), lower end (hinged to B3)
  ML2: [0.75, 0.433012701892, 0.5]    # diagonal 2, lower half at the mid-hinge
  MU2: [0.75, 0.433012701892, 0.5]    # diagonal 2, upper half at the mid-hinge
  DA2: [1, 0, 1]     # diagonal 2, upper end (hinged to A2)
  DB3: [0, 0, 0]     # diagonal 3 (face B3B1), lower end (hinged to B1)
  ML3: [0.25, 0.433012701892, 0.5]    # diagonal 3, lower half at the mid-hinge
  MU3: [0.25, 0.433012701892, 0.5]    # diagonal 3, upper half at the mid-hinge
  DA3: [0.5, 0.866025403784, 1]     # diagonal 3, upper end (hinged to A3)

beams:
  batten_B1: {section: batten, from: B1, to: B2, elements: 3, orientation: [0, 0, 1]}
  batten_B2: {section: batten, from: B2, to: B3, elements: 3, orientation: [0, 0, 1]}
  batten_B3: {section: batten, from: B3, to: B1, elements: 3, orientation: [0, 0, 1]}
  batten_A1: {section: batten, from: A1, to: A2, elements: 3, orientation: [0, 0, 1]}
  batten_A2: {section: batten, from: A2, to: A3, elements: 3, orientation: [0, 0, 1]}
  batten_A3: {section: batten, from: A3, to: A1, elements: 3, orientation: [0, 0, 1]}
  longeron_1: {section: longeron, from: LB1, to: LA1, elements: 5, orientation: [0, 1, 0]}
  longeron_2: {section: longeron, from: LB2, to: LA2, elements: 5, orientation: [-0.866025403784, -0.5, 0]}
  longeron_3: {section: longeron, from: LB3, to: LA3, elements: 5, orientation: [0.866025403784, -0.5, 0]}
  diagonal_1_low: {section: diagonal, from: DB1, to: ML1, elements: 3, orientation: [-0.707106781187, 0, -0.707106781187]}
  diagonal_1_up: {section: diagonal, from: MU1, to: DA1, elements: 3, orientation: [-0.707106781187, 0, -0.707106781187]}
  diagonal_2_low: {section: diagonal, from: DB2, to: ML2, elements: 3, orientation: [0.353553390593, -0.612372435696, -0.707106781187]}
  diagonal_2_up: {section: diagonal, from: MU2, to: DA2, elements: 3, orientation: [0.353553390593, -0.612372435696, -0.707106781187]}
  diagonal_3_low: {section: diagonal, from: DB3, to: ML3, elements: 3, orientation: [0.353553390593, 0.612372435696, -0.707106781187]}
  diagonal_3_up: {section: diagonal, from: MU3, to: DA3, elements: 3, orientation: [0.353553390593, 0.612372435696, -0.707106781187]}

rigid_bodies:   # hinge bodies: 0.2 kg aluminium blocks, about 0.05 m
  hinge_B1: {node: B1, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  hinge_B2: {node: B2, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  hinge_B3: {node: B3, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  hinge_A1: {node: A1, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  hinge_A2: {node: A2, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}
  hinge_A3: {node: A3, mass: 0.2, inertia: [1.0e-4, 1.0e-4, 1.0e-4]}

joints:
  longeron_1_B: {type: hinge, nodes: [B1, LB1], axis: [0, -1, 0]}
  longeron_1_A: {type: hinge, nodes: [A1, LA1], axis: [-0.866025403784, 0.5, 0]}
  longeron_2_B: {type: hinge, nodes: [B2, LB2], axis: [0.866025403784, 0.5, 0]}
  longeron_2_A: {type: hinge, nodes: [A2, LA2], axis: [0, -1, 0]}
  longeron_3_B: {type: hinge, nodes: [B3, LB3], axis: [-0.866025403784, 0.5, 0]}
  longeron_3_A: {type: hinge, nodes: [A3, LA3], axis: [0.866025403784, 0.5, 0]}
  diagonal_1_B: {type: hinge, nodes: [B2, DB1], axis: [-0.707106781187, 0, -0.707106781187]}
  diagonal_1_mid: {type: hinge, nodes: [ML1, MU1], axis: [-0.707106781187, 0, -0.707106781187]}
  diagonal_1_A: {type: hinge, nodes: [A1, DA1], axis: [-0.707106781187, 0, -0.707106781187]}
  diagonal_2_B: {type: hinge, nodes: [B3, DB2], axis: [0.353553390593, -0.612372435696, -0.707106781187]}
  diagonal_2_mid: {type: hinge, nodes: [ML2, MU2], axis: [0.353553390593, -0.612372435696, -0.707106781187]}
  diagonal_2_A: {type: hinge, nodes: [A2, DA2], axis: [0.353553390593, -0.612372435696, -0.707106781187]}
  diagonal_3_B: {type: hinge, nodes: [B1, DB3], axis: [0.353553390593, 0.612372435696, -0.707106781187]}
  diagonal_3_mid: {type: hinge, nodes: [ML3, MU3], axis: [0.353553390593, 0.612372435696, -0.707106781187]}
  diagonal_3_A: {type: hinge, nodes: [A3, DA3], axis: [0.353553390593, 0.612372435696, -0.707106781187]}

supports:   # triangle B lies on the symmetry plane: z, rx, ry fixed; in-plane rigid motion fixed
  B1: [x, y, z, rx, ry]
  B2: [y, z, rx, ry]
  B3: [z, rx, ry]

functions:
  lower:      # vertical displacement of the upper corners: 0 while unlocking, then retraction
    piecewise:
      - {until: 1, constant: 0}
      - {expression: "H * (sqrt(1 - 4/3 * sin(phif * (t - 1) / 2)^2) - 1)"}
    constants: {H: 1.0, phif: 2.07715949447417}
  unlock_1:   # inward travel of mid-hinge 1 (normal to its face): delta, then the folding kinematics
    table: [[0, 0], [0.1, 0.0009276981208], [0.2, 0.001859587015], [0.3, 0.002795660297], [0.4, 0.003735911549], [0.5, 0.004680334328], [0.6, 0.00562892216], [0.7, 0.006581668545], [0.8, 0.007538566952], [0.9, 0.008499610822], [1, 0.009464793569], [1.01, 0.02841611162], [1.02, 0.0385157765], [1.03, 0.04624863448], [1.04, 0.05274024892], [1.05, 0.05844645784], [1.06, 0.06360582045], [1.07, 0.06836165094], [1.08, 0.07280795487], [1.09, 0.07701030044], [1.1, 0.08101655454], [1.11, 0.08486291935], [1.12, 0.08857756264], [1.13, 0.09218291933], [1.14, 0.09569721426], [1.15, 0.09913550568], [1.16, 0.1025104218], [1.17, 0.1058326943], [1.18, 0.1091115522], [1.19, 0.1123550203], [1.2, 0.1155701468], [1.21, 0.1187631812], [1.22, 0.1219397148], [1.23, 0.1251047924], [1.24, 0.1282630036], [1.25, 0.1314185565], [1.26, 0.1345753391], [1.27, 0.1377369702], [1.28, 0.1409068423], [1.29, 0.1440881582], [1.3, 0.147283962], [1.31, 0.1504971663], [1.32, 0.1537305757], [1.33, 0.1569869074], [1.34, 0.1602688098], [1.35, 0.1635788791], [1.36, 0.1669196743], [1.37, 0.1702937308], [1.38, 0.1737035738], [1.39, 0.1771517295], [1.4, 0.1806407373], [1.41, 0.1841731603], [1.42, 0.1877515961], [1.43, 0.1913786875], [1.44, 0.1950571325], [1.45, 0.1987896951], [1.46, 0.202579216], [1.47, 0.2064286231], [1.48, 0.2103409433], [1.49, 0.2143193138], [1.5, 0.2183669947], [1.51, 0.2224873822], [1.52, 0.2266840218], [1.53, 0.2309606241], [1.54, 0.2353210799], [1.55, 0.2397694779], [1.56, 0.2443101236], [1.57, 0.2489475591], [1.58, 0.253686586], [1.59, 0.2585322896], [1.6, 0.263490066], [1.61, 0.2685656517], [1.62, 0.2737651573], [1.63, 0.2790951034], [1.64, 0.2845624625], [1.65, 0.2901747049], [1.66, 0.2959398498], [1.67, 0.3018665244], [1.68, 0.3079640296], [1.69, 0.3142424148], [1.7, 0.3207125636], [1.71, 0.3273862915], [1.72, 0.3342764581], [1.73, 0.3413970975], [1.74, 0.3487635684], [1.75, 0.3563927299], [1.76, 0.3643031471], [1.77, 0.3725153344], [1.78, 0.3810520429], [1.79, 0.3899386048], [1.8, 0.3992033475], [1.81, 0.4088780961], [1.82, 0.4189987877], [1.83, 0.4296062321], [1.84, 0.4407470602], [1.85, 0.4524749244], [1.86, 0.4648520352], [1.87, 0.4779511603], [1.88, 0.4918582674], [1.89, 0.50667609], [1.9, 0.5225290426], [1.91, 0.5395701808], [1.92, 0.5579913593], [1.93, 0.5780386219], [1.94, 0.6000365864], [1.95, 0.6244293281], [1.96, 0.651854075], [1.97, 0.6832876131], [1.98, 0.7203802519], [1.99, 0.7664016723], [2, 0.8302883656]]
  unlock_2:   # inward travel of mid-hinge 2 (normal to its face): delta, then the folding kinematics
    table: [[0, 0], [0.1, 0.0009276981208], [0.2, 0.001859587015], [0.3, 0.002795660297], [0.4, 0.003735911549], [0.5, 0.004680334328], [0.6, 0.00562892216], [0.7, 0.006581668545], [0.8, 0.007538566952], [0.9, 0.008499610822], [1, 0.009464793569], [1.01, 0.02841611162], [1.02, 0.0385157765], [1.03, 0.04624863448], [1.04, 0.05274024892], [1.05, 0.05844645784], [1.06, 0.06360582045], [1.07, 0.06836165094], [1.08, 0.07280795487], [1.09, 0.07701030044], [1.1, 0.08101655454], [1.11, 0.08486291935], [1.12, 0.08857756264], [1.13, 0.09218291933], [1.14, 0.09569721426], [1.15, 0.09913550568], [1.16, 0.1025104218], [1.17, 0.1058326943], [1.18, 0.1091115522], [1.19, 0.1123550203], [1.2, 0.1155701468], [1.21, 0.1187631812], [1.22, 0.1219397148], [1.23, 0.1251047924], [1.24, 0.1282630036], [1.25, 0.1314185565], [1.26, 0.1345753391], [1.27, 0.1377369702], [1.28, 0.1409068423], [1.29, 0.1440881582], [1.3, 0.147283962], [1.31, 0.1504971663], [1.32, 0.1537305757], [1.33, 0.1569869074], [1.34, 0.1602688098], [1.35, 0.1635788791], [1.36, 0.1669196743], [1.37, 0.1702937308], [1.38, 0.1737035738], [1.39, 0.1771517295], [1.4, 0.1806407373], [1.41, 0.1841731603], [1.42, 0.1877515961], [1.43, 0.1913786875], [1.44, 0.1950571325], [1.45, 0.1987896951], [1.46, 0.202579216], [1.47, 0.2064286231], [1.48, 0.2103409433], [1.49, 0.2143193138], [1.5, 0.2183669947], [1.51, 0.2224873822], [1.52, 0.2266840218], [1.53, 0.2309606241], [1.54, 0.2353210799], [1.55, 0.2397694779], [1.56, 0.2443101236], [1.57, 0.2489475591], [1.58, 0.253686586], [1.59, 0.2585322896], [1.6, 0.263490066], [1.61, 0.2685656517], [1.62, 0.2737651573], [1.63, 0.2790951034], [1.64, 0.2845624625], [1.65, 0.2901747049], [1.66, 0.2959398498], [1.67, 0.3018665244], [1.68, 0.3079640296], [1.69, 0.3142424148], [1.7, 0.3207125636], [1.71, 0.3273862915], [1.72, 0.3342764581], [1.73, 0.3413970975], [1.74, 0.3487635684], [1.75, 0.3563927299], [1.76, 0.3643031471], [1.77, 0.3725153344], [1.78, 0.3810520429], [1.79, 0.3899386048], [1.8, 0.3992033475], [1.81, 0.4088780961], [1.82, 0.4189987877], [1.83, 0.4296062321], [1.84, 0.4407470602], [1.85, 0.4524749244], [1.86, 0.4648520352], [1.87, 0.4779511603], [1.88, 0.4918582674], [1.89, 0.50667609], [1.9, 0.5225290426], [1.91, 0.5395701808], [1.92, 0.5579913593], [1.93, 0.5780386219], [1.94, 0.6000365864], [1.95, 0.6244293281], [1.96, 0.651854075], [1.97, 0.6832876131], [1.98, 0.7203802519], [1.99, 0.7664016723], [2, 0.8302883656]]
  unlock_3:   # inward travel of mid-hinge 3 (normal to its face): delta, then the folding kinematics
    table: [[0, 0], [0.1, 0.0009276981208], [0.2, 0.001859587015], [0.3, 0.002795660297], [0.4, 0.003735911549], [0.5, 0.004680334328], [0.6, 0.00562892216], [0.7, 0.006581668545], [0.8, 0.007538566952], [0.9, 0.008499610822], [1, 0.009464793569], [1.01, 0.02841611162], [1.02, 0.0385157765], [1.03, 0.04624863448], [1.04, 0.05274024892], [1.05, 0.05844645784], [1.06, 0.06360582045], [1.07, 0.06836165094], [1.08, 0.07280795487], [1.09, 0.07701030044], [1.1, 0.08101655454], [1.11, 0.08486291935], [1.12, 0.08857756264], [1.13, 0.09218291933], [1.14, 0.09569721426], [1.15, 0.09913550568], [1.16, 0.1025104218], [1.17, 0.1058326943], [1.18, 0.1091115522], [1.19, 0.1123550203], [1.2, 0.1155701468], [1.21, 0.1187631812], [1.22, 0.1219397148], [1.23, 0.1251047924], [1.24, 0.1282630036], [1.25, 0.1314185565], [1.26, 0.1345753391], [1.27, 0.1377369702], [1.28, 0.1409068423], [1.29, 0.1440881582], [1.3, 0.147283962], [1.31, 0.1504971663], [1.32, 0.1537305757], [1.33, 0.1569869074], [1.34, 0.1602688098], [1.35, 0.1635788791], [1.36, 0.1669196743], [1.37, 0.1702937308], [1.38, 0.1737035738], [1.39, 0.1771517295], [1.4, 0.1806407373], [1.41, 0.1841731603], [1.42, 0.1877515961], [1.43, 0.1913786875], [1.44, 0.1950571325], [1.45, 0.1987896951], [1.46, 0.202579216], [1.47, 0.2064286231], [1.48, 0.2103409433], [1.49, 0.2143193138], [1.5, 0.2183669947], [1.51, 0.2224873822], [1.52, 0.2266840218], [1.53, 0.2309606241], [1.54, 0.2353210799], [1.55, 0.2397694779], [1.56, 0.2443101236], [1.57, 0.2489475591], [1.58, 0.253686586], [1.59, 0.2585322896], [1.6, 0.263490066], [1.61, 0.2685656517], [1.62, 0.2737651573], [1.63, 0.2790951034], [1.64, 0.2845624625], [1.65, 0.2901747049], [1.66, 0.2959398498], [1.67, 0.3018665244], [1.68, 0.3079640296], [1.69, 0.3142424148], [1.7, 0.3207125636], [1.71, 0.3273862915], [1.72, 0.3342764581], [1.73, 0.3413970975], [1.74, 0.3487635684], [1.75, 0.3563927299], [1.76, 0.3643031471], [1.77, 0.3725153344], [1.78, 0.3810520429], [1.79, 0.3899386048], [1.8, 0.3992033475], [1.81, 0.4088780961], [1.82, 0.4189987877], [1.83, 0.4296062321], [1.84, 0.4407470602], [1.85, 0.4524749244], [1.86, 0.4648520352], [1.87, 0.4779511603], [1.88, 0.4918582674], [1.89, 0.50667609], [1.9, 0.5225290426], [1.91, 0.5395701808], [1.92, 0.5579913593], [1.93, 0.5780386219], [1.94, 0.6000365864], [1.95, 0.6244293281], [1.96, 0.651854075], [1.97, 0.6832876131], [1.98, 0.7203802519], [1.99, 0.7664016723], [2, 0.8302883656]]

motions:
  - {node: ML1, displacement: [0.612372435696, 0.5, -0.612372435696], function: unlock_1}
  - {node: ML2, displacement: [-0.73919891974, 0.28033008589, -0.612372435696], function: unlock_2}
  - {node: ML3, displacement: [0.126826484044, -0.78033008589, -0.612372435696], function: unlock_3}
  - {node: A1, displacement: [0, 0, 1], function: lower}
  - {node: A2, displacement: [0, 0, 1], function: lower}
  - {node: A3, displacement: [0, 0, 1], function: lower}

analysis:
  type: static
  times: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1, 1.014285714, 1.028571429, 1.042857143, 1.057142857, 1.071428571, 1.085714286, 1.1, 1.114285714, 1.128571429, 1.142857143, 1.157142857, 1.171428571, 1.185714286, 1.2, 1.214285714, 1.228571429, 1.242857143, 1.257142857, 1.271428571, 1.285714286, 1.3, 1.314285714, 1.328571429, 1.342857143, 1.357142857, 1.371428571, 1.385714286, 1.4, 1.414285714, 1.428571429, 1.442857143, 1.457142857, 1.471428571, 1.485714286, 1.5, 1.514285714, 1.528571429, 1.542857143, 1.557142857, 1.571428571, 1.585714286, 1.6, 1.614285714, 1.628571429, 1.642857143, 1.657142857, 1.671428571, 1.685714286, 1.7, 1.714285714, 1.728571429, 1.742857143, 1.757142857, 1.771428571, 1.785714286, 1.8, 1.814285714, 1.828571429, 1.842857143, 1.857142857, 1.871428571, 1.885714286, 1.9, 1.914285714, 1.928571429, 1.942857143, 1.957142857, 1.971428571, 1.985714286, 2]

output:
  file: deployable_truss.h5
