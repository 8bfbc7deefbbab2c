"""Physical-group names shared by every structure mesh.

A structure mesh made in gmsh (ours or a user's) is usable by :mod:`structure` when it has

* a physical group on the cells (2-D surfaces or 3-D volumes), any name; ours are called
  :data:`DOMAIN`;
* a physical group named :data:`CLAMPED` on boundary facets (lines in 2-D, surfaces in 3-D):
  held fixed (u = 0);
* a physical group named :data:`INTERFACE` on boundary facets: the wetted surface that carries
  the fluid load (or the test load).

In gmsh's Python API::

    gmsh.model.addPhysicalGroup(2, [surface], name="solid")        # gmsh >= 4.9
    gmsh.model.addPhysicalGroup(1, [bottom_line], name="clamped")
    gmsh.model.addPhysicalGroup(1, [left_line], name="interface")

    tag = gmsh.model.addPhysicalGroup(1, [left_line])               # gmsh 4.8 (Debian 12)
    gmsh.model.setPhysicalName(1, tag, "interface")
"""
CLAMPED = "clamped"
INTERFACE = "interface"
DOMAIN = "solid"
