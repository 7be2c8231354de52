"""The body of revolution of an axisymmetric run in ParaView: the README's recipe as a
script (pvpython, not the venv's python).

    xvfb-run -a pvpython studies/paraview_revolve.py RUN/solution.pvd [OUT.png [ANGLE]]

Extract Surface (Rotational Extrusion takes polygonal data), Transform with Rotate
(90, 0, 0) (the file's y axis, the symmetry axis, onto ParaView's z axis, about which the
extrusion turns), Rotational Extrusion over ANGLE degrees (default 270: the cut shows the
meridian plane) at 72 steps; coloured by the speed. Prints the body's bounds (a round
silo of diameter W and height H: x, y in [-W/2, W/2], z in [0, H]); without OUT.png it
renders nothing (no display needed: pvpython --force-offscreen-rendering).
"""

import sys

from paraview.simple import (
    ColorBy,
    ExtractSurface,
    GetActiveViewOrCreate,
    OpenDataFile,
    ResetCamera,
    RotationalExtrusion,
    SaveScreenshot,
    Show,
    Transform,
)


def revolve(solution: str, angle: float):
    """The extruded body of ``solution`` (a ParaView proxy)."""
    surface = ExtractSurface(Input=OpenDataFile(solution))
    axis_up = Transform(Input=surface)
    axis_up.Transform = "Transform"
    axis_up.Transform.Rotate = [90.0, 0.0, 0.0]
    body = RotationalExtrusion(Input=axis_up)
    body.Resolution = 72
    body.Angle = angle
    body.UpdatePipeline()
    return body


def main(argv: list[str]) -> None:
    body = revolve(argv[0], float(argv[2]) if len(argv) > 2 else 270.0)
    print("bounds", list(body.GetDataInformation().GetBounds()))
    if len(argv) < 2:
        return
    view = GetActiveViewOrCreate("RenderView")
    view.ViewSize = [700, 700]
    display = Show(body, view)
    ColorBy(display, ("POINTS", "velocity", "Magnitude"))
    display.RescaleTransferFunctionToDataRange(True)
    display.SetScalarBarVisibility(view, True)
    view.CameraPosition, view.CameraFocalPoint = [0.35, -0.35, 0.3], [0.0, 0.0, 0.08]
    view.CameraViewUp = [0.0, 0.0, 1.0]
    ResetCamera()
    SaveScreenshot(argv[1], view)


if __name__ == "__main__":
    main(sys.argv[1:])
