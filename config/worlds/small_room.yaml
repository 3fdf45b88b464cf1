# A 20 x 20 m walled yard for fast tests: textured walls, a pillar and a low box, all textured. The
# textureless hazards a sparse monocular VIO cannot see (rods, a bus roof) live in earthquake and
# small_field; the end-to-end flight tests here assert that the stack flies without a collision.
name: small_room
bounds: {lo: [-9.0, -9.0, 0.0], hi: [9.0, 9.0, 5.0]}
start: {position: [-6.0, 0.0, 1.5], yaw: 0.0}
primitives:
  - {type: ground, size: [20.0, 20.0], texture: 0.5}
  - {type: box, base: [0.0, 9.5, 0.0], size: [20.0, 1.0, 5.0], texture: 1.5}
  - {type: box, base: [0.0, -9.5, 0.0], size: [20.0, 1.0, 5.0], texture: 1.5}
  - {type: box, base: [9.5, 0.0, 0.0], size: [1.0, 18.0, 5.0], texture: 1.5}
  - {type: box, base: [-9.5, 0.0, 0.0], size: [1.0, 18.0, 5.0], texture: 1.5}
  - {type: box, base: [2.0, 0.0, 0.0], size: [2.0, 2.0, 4.0], texture: 2.0}
  - {type: box, base: [0.0, 5.0, 0.0], size: [3.0, 2.0, 2.0], texture: 1.0}
