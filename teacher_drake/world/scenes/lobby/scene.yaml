name: lobby
boundary:
- - -10.0
  - -7.0
- - 6.0
  - -7.0
- - 6.0
  - -1.25
- - 14.3
  - -1.25
- - 14.3
  - 1.25
- - 6.0
  - 1.25
- - 6.0
  - 7.0
- - -10.0
  - 7.0
obstacles:
- name: wall_south
  shape: box
  height: 3.0
  center:
  - -2.0
  - -7.15
  yaw: 0.0
  radius: 0.0
  size:
  - 16.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: plaster.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_north
  shape: box
  height: 3.0
  center:
  - -2.0
  - 7.15
  yaw: 0.0
  radius: 0.0
  size:
  - 16.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: plaster.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_west
  shape: box
  height: 3.0
  center:
  - -10.15
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 0.3
  - 14.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: plaster.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_east_s
  shape: box
  height: 3.0
  center:
  - 6.15
  - -4.275
  yaw: 0.0
  radius: 0.0
  size:
  - 0.3
  - 6.05
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: plaster.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_east_n
  shape: box
  height: 3.0
  center:
  - 6.15
  - 4.275
  yaw: 0.0
  radius: 0.0
  size:
  - 0.3
  - 6.05
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: plaster.png
  texture_size_m: 1.0
  mesh: ''
- name: corridor_s
  shape: box
  height: 3.0
  center:
  - 10.3
  - -1.4
  yaw: 0.0
  radius: 0.0
  size:
  - 8.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: corridor_wall.png
  texture_size_m: 1.0
  mesh: ''
- name: corridor_n
  shape: box
  height: 3.0
  center:
  - 10.3
  - 1.4
  yaw: 0.0
  radius: 0.0
  size:
  - 8.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: corridor_wall.png
  texture_size_m: 1.0
  mesh: ''
- name: corridor_end
  shape: box
  height: 3.0
  center:
  - 14.45
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 0.3
  - 3.1
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: corridor_wall.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_0
  shape: cylinder
  height: 3.0
  center:
  - -6.0
  - -3.5
  yaw: 0.0
  radius: 0.35
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_1
  shape: box
  height: 3.0
  center:
  - -6.0
  - 3.5
  yaw: 0.0
  radius: 0.0
  size:
  - 0.7
  - 0.7
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_2
  shape: cylinder
  height: 3.0
  center:
  - -1.0
  - -3.5
  yaw: 0.0
  radius: 0.35
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_3
  shape: box
  height: 3.0
  center:
  - -1.0
  - 3.5
  yaw: 0.0
  radius: 0.0
  size:
  - 0.7
  - 0.7
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_4
  shape: cylinder
  height: 3.0
  center:
  - 3.5
  - -3.5
  yaw: 0.0
  radius: 0.35
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: pillar_5
  shape: box
  height: 3.0
  center:
  - 3.5
  - 3.5
  yaw: 0.0
  radius: 0.0
  size:
  - 0.7
  - 0.7
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: marble.png
  texture_size_m: 1.0
  mesh: ''
- name: sofa_0
  shape: box
  height: 0.8
  center:
  - -8.4
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 0.9
  - 2.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: sofa.png
  texture_size_m: 0.5
  mesh: ''
- name: sofa_1
  shape: box
  height: 0.8
  center:
  - -3.5
  - -6.2
  yaw: 0.0
  radius: 0.0
  size:
  - 2.2
  - 0.9
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: sofa.png
  texture_size_m: 0.5
  mesh: ''
- name: table_0
  shape: cylinder
  height: 0.45
  center:
  - -6.8
  - 0.0
  yaw: 0.0
  radius: 0.45
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: desk.png
  texture_size_m: 0.5
  mesh: ''
- name: table_1
  shape: cylinder
  height: 0.45
  center:
  - -3.5
  - -4.9
  yaw: 0.0
  radius: 0.4
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: desk.png
  texture_size_m: 0.5
  mesh: ''
- name: reception
  shape: box
  height: 1.1
  center:
  - 1.5
  - 5.6
  yaw: 0.0
  radius: 0.0
  size:
  - 3.2
  - 0.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: desk.png
  texture_size_m: 0.6
  mesh: ''
- name: plant_0
  shape: cylinder
  height: 1.2
  center:
  - 5.2
  - -6.2
  yaw: 0.0
  radius: 0.35
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.4
  mesh: ''
- name: plant_1
  shape: cylinder
  height: 1.2
  center:
  - -9.3
  - 6.3
  yaw: 0.0
  radius: 0.35
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.4
  mesh: ''
- name: bench
  shape: box
  height: 0.45
  center:
  - 1.0
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 1.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: desk.png
  texture_size_m: 0.6
  mesh: ''
floor:
  color:
  - 0.5
  - 0.5
  - 0.5
  texture: floor_tiles.png
  texture_size_m: 1.2
  mesh: ''
camera:
  width: 80
  height: 40
  fov_x_deg: 110.0
  mount_height_m: 0.4
  mount_forward_m: 0.1
  pitch_deg: 0.0
  near_m: 0.05
  far_m: 30.0
lighting:
  lights:
  - kind: directional
    direction:
    - 0.2
    - -0.3
    - -1.0
    position:
    - 0.0
    - 0.0
    - 3.0
    intensity: 0.8
    color:
    - 1.0
    - 1.0
    - 1.0
  - kind: directional
    direction:
    - -0.5
    - 0.6
    - -0.4
    position:
    - 0.0
    - 0.0
    - 3.0
    intensity: 0.4
    color:
    - 1.0
    - 1.0
    - 1.0
  background:
  - 0.9
  - 0.9
  - 0.88
  headlight: 0.55
description: Walled lobby with pillars, sofas, tables, a reception desk and a corridor
  to the east.
