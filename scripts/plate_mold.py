#!/usr/bin/env python3
"""Writes scenes/molds/plate-step.stl: the cavity of a plate mold with a sharp step insert on its
floor, as a closed, outward-oriented ascii STL of the fluid region (the scene reads it with
fluid = "inside").

The cavity is 40 x 12 mm (x, y) and 10 mm high (z, open to the plunger, which closes it from
above); the step insert fills x > 5 mm to a height of 2 mm. Its cross-section in x-z is the
L-shaped polygon (-20,0) (5,0) (5,2) (20,2) (20,10) (-20,10) mm, extruded over -6 <= y <= 6 mm.
The step's top edge (x = 5 mm, z = 2 mm) is a sharp convex edge of the solid: a 270-degree
fluid wedge around a 90-degree solid one.

usage: scripts/plate_mold.py [OUT.stl]
"""
import sys

MM = 1e-3
# The L-shaped cross-section, counter-clockwise in the (x, z) plane, mm.
SECTION = [(-20, 0), (5, 0), (5, 2), (20, 2), (20, 10), (-20, 10)]
Y0, Y1 = -6, 6


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b))


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def facet(out, a, b, c):
    n = cross(sub(b, a), sub(c, a))
    length = sum(x * x for x in n) ** 0.5
    n = tuple(x / length for x in n)
    out.append("facet normal %g %g %g\n outer loop\n" % n)
    for v in (a, b, c):
        out.append("  vertex %.9g %.9g %.9g\n" % tuple(x * MM for x in v))
    out.append(" endloop\nendfacet\n")


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else "scenes/molds/plate-step.stl"
    out = ["solid plate_step\n"]
    pts = [(x, z) for x, z in SECTION]
    n = len(pts)
    # Side walls: one quad per edge of the section, outward normals.
    for k in range(n):
        (xa, za), (xb, zb) = pts[k], pts[(k + 1) % n]
        a0, b0, a1, b1 = (xa, Y0, za), (xb, Y0, zb), (xa, Y1, za), (xb, Y1, zb)
        # The section runs counter-clockwise in the (x, z) plane, so the outward normal of the
        # edge a -> b is (dz, 0, -dx): (b0 - a0) x (b1 - a0) would point inwards.
        facet(out, a0, b1, b0)
        facet(out, a0, a1, b1)
    # End caps at y = Y0 (normal -y) and y = Y1 (normal +y): the L triangulated on its own six
    # vertices (no vertex on another triangle's edge, so every edge has exactly two triangles).
    for i, j, k in [(0, 1, 2), (0, 2, 5), (2, 4, 5), (2, 3, 4)]:
        (xa, za), (xb, zb), (xc, zc) = pts[i], pts[j], pts[k]
        # Counter-clockwise in (x, z) is an outward (-y) normal at y = Y0.
        facet(out, (xa, Y0, za), (xb, Y0, zb), (xc, Y0, zc))
        facet(out, (xa, Y1, za), (xc, Y1, zc), (xb, Y1, zb))
    out.append("endsolid plate_step\n")
    open(path, "w").write("".join(out))


if __name__ == "__main__":
    main()
