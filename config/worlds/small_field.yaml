# A 20 x 20 m open field for fast tests: four trees and a bus with a textureless roof.
name: small_field
bounds: {lo: [-10.0, -10.0, 0.0], hi: [10.0, 10.0, 8.0]}
start: {position: [-8.0, 0.0, 1.5], yaw: 0.0}
primitives:
  - {type: ground, size: [24.0, 24.0], texture: 0.5}
  - {type: tree, position: [0.0, 4.0, 0.0]}
  - {type: tree, position: [4.0, -3.0, 0.0], crown_radius: 1.5}
  - {type: tree, position: [-3.0, -5.0, 0.0], trunk_height: 2.5}
  - {type: tree, position: [6.0, 6.0, 0.0]}
  - {type: bus, base: [2.0, 0.0, 0.0], yaw: 0.3}
