"""Small robots written out as URDF text, shared by the unit tests of collisions and scenes."""


def chain(radius: float) -> str:
    """base (welded) with a sphere at the origin; link1 (no geometry) and link2 turn about z through
    it, link2's sphere 0.11 m up the axis: the two spheres are 0.11 - 2 radius apart at every q."""
    inertia = (
        '<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    sphere = f'<geometry><sphere radius="{radius}"/></geometry>'
    return f"""<?xml version="1.0"?>
<robot name="chain">
  <link name="world"/>
  <link name="base">{inertia}<collision>{sphere}</collision></link>
  <link name="link1">{inertia}</link>
  <link name="link2">{inertia}<collision><origin xyz="0 0 0.11"/>{sphere}</collision></link>
  <joint name="fix" type="fixed"><parent link="world"/><child link="base"/></joint>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>
"""


POINT = """<?xml version="1.0"?>
<robot name="point">
  <link name="world"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="ball">
    <inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="x" type="prismatic"><parent link="world"/><child link="a"/><axis xyz="1 0 0"/></joint>
  <joint name="y" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint>
  <joint name="z" type="prismatic"><parent link="b"/><child link="ball"/><axis xyz="0 0 1"/></joint>
</robot>
"""
