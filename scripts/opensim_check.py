#!/usr/bin/env python3
"""Load a `midsole export opensim` folder in OpenSim and compute, with OpenSim alone:

* the model's total mass, its whole-body centre of mass and the positions of its
  markers (the contact points) at every node of the motion;
* the largest difference between the motion's increments (q_i − q_{i−1})/h and the
  exported speeds (zero up to the solver tolerance for a backward-Euler solution);
* the generalised forces of OpenSim's InverseDynamicsSolver at every node, fed the
  exported coordinates (motion.mot), speeds (states.sto) and accelerations
  (accelerations.sto), with the exported external loads (external_loads.xml + grf.mot);
* the same with OpenSim's InverseDynamicsTool on motion.mot alone (it fits splines to
  the coordinates and differentiates them: a looser, independent check).

Writes JSON to the path given as the second argument. It compares nothing itself:
midsole's numbers stay in the Rust test (tests/opensim_export.rs) that runs it.

usage: opensim_check.py EXPORT_DIR OUT.json
"""

import json
import math
import sys
import tempfile
from pathlib import Path

import opensim as osim


def read_table(path):
    """(times, labels, rows) of an OpenSim .mot/.sto file, read by OpenSim."""
    t = osim.TimeSeriesTable(str(path))
    labels = list(t.getColumnLabels())
    times = list(t.getIndependentColumn())
    rows = []
    for i in range(t.getNumRows()):
        r = t.getRowAtIndex(i)
        rows.append([r[j] for j in range(len(labels))])
    return times, labels, rows


def column(table, name):
    _, labels, rows = table
    j = labels.index(name)
    return [r[j] for r in rows]


def model_with_loads(export_dir):
    """The exported model with the exported ExternalLoads (which read their data file)."""
    model = osim.Model(str(export_dir / "model.osim"))
    loads = osim.ExternalLoads(str(export_dir / "external_loads.xml"), True)
    model.addModelComponent(loads)
    return model


def main(export_dir, out_path):
    export_dir = Path(export_dir)
    model = model_with_loads(export_dir)
    state = model.initSystem()
    coords = model.getCoordinateSet()
    names = [coords.get(i).getName() for i in range(coords.getSize())]
    # Position of each coordinate in OpenSim's mobility (u) vector: give every speed
    # a distinct value and look where it lands.
    for i, n in enumerate(names):
        coords.get(n).setSpeedValue(state, float(i + 1))
    u = state.getU()
    u_index = {n: next(k for k in range(u.size()) if u.get(k) == float(i + 1)) for i, n in enumerate(names)}

    motion = read_table(export_dir / "motion.mot")
    states = read_table(export_dir / "states.sto")
    accel = read_table(export_dir / "accelerations.sto")
    times = motion[0]
    rotational = {n: coords.get(n).getMotionType() == osim.Coordinate.Rotational for n in names}
    q = {n: [math.radians(v) if rotational[n] else v for v in column(motion, n)] for n in names}
    path = {n: "/jointset/%s/%s" % (coords.get(n).getJoint().getName(), n) for n in names}
    q_states = {n: column(states, path[n] + "/value") for n in names}
    qd = {n: column(states, path[n] + "/speed") for n in names}
    qdd = {n: column(accel, n) for n in names}

    solver = osim.InverseDynamicsSolver(model)
    tau = {n: [] for n in names}
    com = []
    markers = model.getMarkerSet()
    marker_names = [markers.get(k).getName() for k in range(markers.getSize())]
    marker_pos = {m: [] for m in marker_names}
    for i, t in enumerate(times):
        state.setTime(t)
        for n in names:
            c = coords.get(n)
            c.setValue(state, q[n][i], False)
            c.setSpeedValue(state, qd[n][i])
        model.realizeAcceleration(state)
        udot = osim.Vector(state.getNU(), 0.0)
        for n in names:
            udot.set(u_index[n], qdd[n][i])
        f = solver.solve(state, udot)
        for n in names:
            tau[n].append(f.get(u_index[n]))
        p = model.calcMassCenterPosition(state)
        com.append([p.get(0), p.get(1), p.get(2)])
        for m in marker_names:
            g = markers.get(m).getLocationInGround(state)
            marker_pos[m].append([g.get(0), g.get(1), g.get(2)])
    mass = model.getTotalMass(state)
    # The motion's increments against its speeds: backward Euler makes
    # q̇_i = (q_i − q_{i−1})/h at every node, across the mirrored half too.
    kinematic = max(
        abs((q[n][i] - q[n][i - 1]) / (times[i] - times[i - 1]) - qd[n][i])
        for n in names
        for i in range(1, len(times))
    )
    # .mot (degrees) against states.sto (radians): the two files carry the same motion.
    mot_vs_states = max(abs(q[n][i] - q_states[n][i]) for n in names for i in range(len(times)))

    # Second, looser check: the Inverse Dynamics tool on motion.mot.
    with tempfile.TemporaryDirectory() as tmp:
        tool = osim.InverseDynamicsTool()
        # The tool keeps a pointer to the model: hold a reference while it runs.
        tool_model = osim.Model(str(export_dir / "model.osim"))
        tool_model.initSystem()
        tool.setModel(tool_model)
        tool.setCoordinatesFileName(str(export_dir / "motion.mot"))
        tool.setExternalLoadsFileName(str(export_dir / "external_loads.xml"))
        tool.setLowpassCutoffFrequency(-1.0)
        tool.setStartTime(times[0])
        tool.setEndTime(times[-1])
        tool.setResultsDir(tmp)
        tool.setOutputGenForceFileName("id_tool.sto")
        ok = tool.run()
        id_times, id_labels, id_rows = read_table(Path(tmp) / "id_tool.sto")
    id_tool = {lab: [r[j] for r in id_rows] for j, lab in enumerate(id_labels)}

    result = {
        "opensim_version": osim.__version__,
        "coordinates": names,
        "times": times,
        "mass": mass,
        "com": com,
        "markers": marker_pos,
        "display_shapes": sorted(
            c.getName()
            for c in model.getComponentsList()
            if c.getConcreteClassName() in ("Cylinder", "Ellipsoid")
        ),
        "id_solver": tau,
        "mot_vs_states_max_abs_rad": mot_vs_states,
        "kinematic_residual_max": kinematic,
        "id_tool_ok": bool(ok),
        "id_tool_times": id_times,
        "id_tool": id_tool,
    }
    Path(out_path).write_text(json.dumps(result))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
