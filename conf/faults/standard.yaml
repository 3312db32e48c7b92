# @package env.faults
# What goes wrong in a running cell now and then, each rate the probability that one attempt meets it (drawn per
# attempt from (seed, episode); docs/sensing.md "Faults in the cell" says what the cell does about each). No public
# source gives these rates for a pharmacy picking cell; each is an assumption, set from the source named beside it
# and rounded up so that an evaluation of a few thousand attempts meets every fault.
name: standard
vacuum_lost: 0.005       # 1 in 200 picks: assumption (no published rate for boxed packs; mixed-item bin picking
                         # reports dropped items among suction's common failures)
vacuum_leak_share: 0.5   # half a torn or lifting lip (slow leak), half a cut supply (hose, valve): assumption
frame_dropped: 0.002     # USB3 RGB-D cameras time out on a frame now and then (librealsense "Frame didn't arrive
                         # within 5000" reports); 1 in 500 pictures: assumption
frame_frozen: 0.001      # a driver handing over its last buffer again: assumption, half the drop rate
depth_dropout: 0.002     # bursts of invalid stereo depth (IR interference, glare): assumption
frame_burst: [1, 3]      # 1-3 bad frames in a row: a third outlast the cell's 2 retakes
depth_dropout_share: [0.3, 0.7]
camera_knocked: 0.001    # a knock on the camera bracket (cleaning, restocking): ~once per 1,000 picks, assumption
camera_knock_deg: [0.5, 2.0]  # the issue's range
load_cell_drift: 0.01    # zero drift is continuous in a real cell (temperature: ~0.02% of full scale per degree C
                         # on a strain-gauge cell, cable strain); 1% of attempts drifted 5-40 g: assumption
load_cell_drift_g: [5.0, 40.0]
robot_stopped: 0.002     # protective stops (a light curtain broken, a drive fault): assumption
