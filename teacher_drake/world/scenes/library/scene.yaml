name: library
boundary:
- - -9.0
  - -7.0
- - 9.0
  - -7.0
- - 9.0
  - 7.0
- - -9.0
  - 7.0
obstacles:
- name: wall_south
  shape: box
  height: 3.0
  center:
  - 0.0
  - -7.15
  yaw: 0.0
  radius: 0.0
  size:
  - 18.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wall_panel.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_north
  shape: box
  height: 3.0
  center:
  - 0.0
  - 7.15
  yaw: 0.0
  radius: 0.0
  size:
  - 18.6
  - 0.3
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wall_panel.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_west
  shape: box
  height: 3.0
  center:
  - -9.15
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
  texture: wall_panel.png
  texture_size_m: 1.0
  mesh: ''
- name: wall_east
  shape: box
  height: 3.0
  center:
  - 9.15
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
  texture: wall_panel.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_0_0
  shape: box
  height: 2.0
  center:
  - -7.6
  - -3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_0_1
  shape: box
  height: 2.0
  center:
  - -7.6
  - 3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_a.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_1_0
  shape: box
  height: 2.0
  center:
  - -5.3999999999999995
  - -3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_a.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_1_1
  shape: box
  height: 2.0
  center:
  - -5.3999999999999995
  - 3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_2_0
  shape: box
  height: 2.0
  center:
  - -3.1999999999999993
  - -3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_2_1
  shape: box
  height: 2.0
  center:
  - -3.1999999999999993
  - 3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_a.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_3_0
  shape: box
  height: 2.0
  center:
  - -0.9999999999999991
  - -3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_a.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_3_1
  shape: box
  height: 2.0
  center:
  - -0.9999999999999991
  - 3.6
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.8
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_e_0
  shape: box
  height: 2.0
  center:
  - 5.5
  - 3.8
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: shelf_e_1
  shape: box
  height: 2.0
  center:
  - 7.7
  - 3.8
  yaw: 0.0
  radius: 0.0
  size:
  - 0.5
  - 4.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: books_b.png
  texture_size_m: 1.0
  mesh: ''
- name: table_0
  shape: box
  height: 0.75
  center:
  - 2.0
  - -3.5
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.9
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: table.png
  texture_size_m: 0.6
  mesh: ''
- name: chair_0_0
  shape: box
  height: 0.9
  center:
  - 2.0
  - -4.25
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
- name: chair_0_1
  shape: box
  height: 0.9
  center:
  - 2.0
  - -2.75
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
- name: table_1
  shape: box
  height: 0.75
  center:
  - 5.8
  - -3.5
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.9
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: table.png
  texture_size_m: 0.6
  mesh: ''
- name: chair_1_0
  shape: box
  height: 0.9
  center:
  - 5.8
  - -4.25
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
- name: chair_1_1
  shape: box
  height: 0.9
  center:
  - 5.8
  - -2.75
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
- name: table_2
  shape: box
  height: 0.75
  center:
  - 2.0
  - 3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.9
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: table.png
  texture_size_m: 0.6
  mesh: ''
- name: chair_2_0
  shape: box
  height: 0.9
  center:
  - 2.0
  - 2.25
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
- name: chair_2_1
  shape: box
  height: 0.9
  center:
  - 2.0
  - 3.75
  yaw: 0.0
  radius: 0.0
  size:
  - 0.45
  - 0.45
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: chair.png
  texture_size_m: 0.45
  mesh: ''
floor:
  color:
  - 0.5
  - 0.5
  - 0.5
  texture: carpet.png
  texture_size_m: 1.5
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
    - -0.3
    - 0.2
    - -1.0
    position:
    - 0.0
    - 0.0
    - 3.0
    intensity: 0.75
    color:
    - 1.0
    - 1.0
    - 1.0
  - kind: directional
    direction:
    - 0.6
    - -0.5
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
  - 0.85
  - 0.82
  - 0.75
  headlight: 0.6
description: Library with two blocks of shelf aisles, reading tables and chairs.
