# yaml-language-server: $schema=../../schemas/station.schema.json
# An example hardware station: an xArm and an MT-SICS balance on a serial port. Edit the
# address, port and poses to match your bench, then: quama-dose run recipe.yaml --station this.yaml
station: lab-bench
arm:
  xarm:
    address: "192.168.1.200"
    speed_mm_s: 100
    accel_mm_s2: 500
    tool_offset_mm: [0, 0, 120]
    # The slot whose container is in the gripper (there is no gripper control): load it
    # by hand; a pour from another slot stops and asks for that container.
    held: A
balance:
  mtsics:
    serial: {port: /dev/ttyUSB0, baud: 9600}
    resolution_g: 0.01
    capacity_g: 620
vessel:
  container: beaker-600
  capacity_g: 450
  empty_g: 120
  pose: [400, 0, 200, 0, 0, 0]
slots:
  A: {pose: [250, -200, 130, 0, 0, 0], container: A, contents: {material: water, fill_g: 250}}
  B: {pose: [250, -100, 130, 0, 0, 0], container: B, contents: {material: glycerol, fill_g: 300}}
  C: {pose: [250, 0, 130, 0, 0, 0], container: E, contents: {material: red-beans, fill_g: 200}}
  D: {pose: [250, 100, 130, 0, 0, 0], container: F, contents: {material: green-beans, fill_g: 250}}
