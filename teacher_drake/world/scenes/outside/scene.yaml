name: outside
boundary:
- - -12.0
  - -9.5
- - 12.0
  - -9.5
- - 12.0
  - 9.5
- - -12.0
  - 9.5
obstacles:
- name: building_0
  shape: box
  height: 6.0
  center:
  - 0.0
  - 10.5
  yaw: 0.0
  radius: 0.0
  size:
  - 26.0
  - 1.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: facade_a.png
  texture_size_m: 1.5
  mesh: ''
- name: building_1
  shape: box
  height: 6.0
  center:
  - 0.0
  - -10.5
  yaw: 0.0
  radius: 0.0
  size:
  - 26.0
  - 1.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: facade_b.png
  texture_size_m: 1.5
  mesh: ''
- name: building_2
  shape: box
  height: 6.0
  center:
  - -13.5
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.0
  - 20.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: facade_b.png
  texture_size_m: 1.5
  mesh: ''
- name: building_3
  shape: box
  height: 6.0
  center:
  - 13.5
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.0
  - 20.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: facade_a.png
  texture_size_m: 1.5
  mesh: ''
- name: lamp_0
  shape: cylinder
  height: 3.5
  center:
  - -8.0
  - -6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_1
  shape: cylinder
  height: 3.5
  center:
  - -8.0
  - 6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_2
  shape: cylinder
  height: 3.5
  center:
  - 0.0
  - -6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_3
  shape: cylinder
  height: 3.5
  center:
  - 0.0
  - 6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_4
  shape: cylinder
  height: 3.5
  center:
  - 8.0
  - -6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_5
  shape: cylinder
  height: 3.5
  center:
  - 8.0
  - 6.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_6
  shape: cylinder
  height: 3.5
  center:
  - -4.0
  - 0.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: lamp_7
  shape: cylinder
  height: 3.5
  center:
  - 4.0
  - 0.0
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.5
  mesh: ''
- name: bench_0
  shape: box
  height: 0.45
  center:
  - -6.0
  - -3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_1
  shape: box
  height: 0.45
  center:
  - -6.0
  - 3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_2
  shape: box
  height: 0.45
  center:
  - 6.0
  - -3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_3
  shape: box
  height: 0.45
  center:
  - 6.0
  - 3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_4
  shape: box
  height: 0.45
  center:
  - -2.0
  - -7.5
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_5
  shape: box
  height: 0.45
  center:
  - 2.0
  - 7.5
  yaw: 0.0
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: bench_6
  shape: box
  height: 0.45
  center:
  - 10.0
  - 0.0
  yaw: 1.5707963267948966
  radius: 0.0
  size:
  - 1.8
  - 0.55
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: wood.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_0
  shape: box
  height: 0.7
  center:
  - -10.0
  - -8.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_1
  shape: box
  height: 0.7
  center:
  - -10.0
  - 8.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_2
  shape: box
  height: 0.7
  center:
  - 10.0
  - -8.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_3
  shape: box
  height: 0.7
  center:
  - 10.0
  - 8.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_4
  shape: box
  height: 0.7
  center:
  - -2.0
  - 3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_box_5
  shape: box
  height: 0.7
  center:
  - 2.0
  - -3.0
  yaw: 0.0
  radius: 0.0
  size:
  - 1.2
  - 1.2
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_round_0
  shape: cylinder
  height: 0.6
  center:
  - -3.0
  - -3.5
  yaw: 0.0
  radius: 0.6
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_round_1
  shape: cylinder
  height: 0.6
  center:
  - 3.0
  - 3.5
  yaw: 0.0
  radius: 0.6
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: planter_round_2
  shape: cylinder
  height: 0.6
  center:
  - -9.0
  - 0.0
  yaw: 0.0
  radius: 0.6
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: foliage.png
  texture_size_m: 0.6
  mesh: ''
- name: bollard_0
  shape: cylinder
  height: 0.9
  center:
  - -1.5
  - -1.5
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.3
  mesh: ''
- name: bollard_1
  shape: cylinder
  height: 0.9
  center:
  - -0.5
  - -1.5
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.3
  mesh: ''
- name: bollard_2
  shape: cylinder
  height: 0.9
  center:
  - 0.5
  - -1.5
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.3
  mesh: ''
- name: bollard_3
  shape: cylinder
  height: 0.9
  center:
  - 1.5
  - -1.5
  yaw: 0.0
  radius: 0.12
  size:
  - 0.0
  - 0.0
  vertices: []
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: metal.png
  texture_size_m: 0.3
  mesh: ''
- name: kiosk
  shape: prism
  height: 2.6
  center:
  - 0.0
  - 0.0
  yaw: 0.0
  radius: 0.0
  size:
  - 0.0
  - 0.0
  vertices:
  - - 6.6
    - -0.2
  - - 6.05
    - 0.7526279441628825
  - - 4.95
    - 0.7526279441628827
  - - 4.4
    - -0.19999999999999987
  - - 4.949999999999999
    - -1.1526279441628824
  - - 6.05
    - -1.1526279441628826
  color:
  - 0.6
  - 0.6
  - 0.6
  texture: kiosk.png
  texture_size_m: 1.0
  mesh: ''
floor:
  color:
  - 0.5
  - 0.5
  - 0.5
  texture: paving.png
  texture_size_m: 2.0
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
    - 0.4
    - 0.3
    - -1.0
    position:
    - 0.0
    - 0.0
    - 3.0
    intensity: 0.9
    color:
    - 1.0
    - 1.0
    - 1.0
  - kind: directional
    direction:
    - -0.6
    - -0.5
    - -0.4
    position:
    - 0.0
    - 0.0
    - 3.0
    intensity: 0.35
    color:
    - 1.0
    - 1.0
    - 1.0
  background:
  - 0.62
  - 0.75
  - 0.92
  headlight: 0.45
description: Open plaza with lamp poles, benches, planters, bollards and a kiosk,
  framed by building fronts.
