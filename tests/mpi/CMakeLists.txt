# The invariant of the decomposition: any rank count and any decomposition give snapshots and
# gauges bitwise identical to the 1-rank run. Label mpi; names end in _npN.
set(SPH_IDENTITY ${CMAKE_CURRENT_SOURCE_DIR}/identity.sh)
set(SPH_CASES ${PROJECT_SOURCE_DIR}/engine/cases)
string(REPLACE ";" " " SPH_MPIRUN_STR "${SPH_MPIRUN}")

# name dim np expect sets...
function(sph_identity_test name dim np expect)
  set(case ${SPH_CASES}/dam_break_${dim}.json)
  set(ref ${CMAKE_CURRENT_BINARY_DIR}/ref_${dim})
  add_test(NAME ${name}_np${np}
           COMMAND ${SPH_IDENTITY} ${np} ${case} ${ref} ${CMAKE_CURRENT_BINARY_DIR}/${name}_np${np} ${SPH_SETS_${dim}} ${ARGN})
  set_tests_properties(${name}_np${np} PROPERTIES LABELS mpi FIXTURES_REQUIRED ref_${dim} TIMEOUT 400
    ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR};EXPECT=${expect}")
endfunction()

set(SPH_SETS_2d --set particle_spacing=0.04 --set time.end=0.3 --set output.snapshot_interval=0.1)
set(SPH_SETS_3d --set particle_spacing=0.1 --set time.end=0.15 --set output.snapshot_interval=0.05)
foreach(dim 2d 3d)
  add_test(NAME mpi_reference_${dim}_np1
           COMMAND $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_${dim}.json --out ${CMAKE_CURRENT_BINARY_DIR}/ref_${dim} --quiet ${SPH_SETS_${dim}})
  set_tests_properties(mpi_reference_${dim}_np1 PROPERTIES LABELS mpi FIXTURES_SETUP ref_${dim} TIMEOUT 300
    ENVIRONMENT OMP_NUM_THREADS=1)
endforeach()

# 2D: boundary through the middle of the fluid column (x = 1), along the free surface (y = H),
# through the tank's wall corner (x = 0 and y = 0), and automatic grids.
sph_identity_test(mpi_identity_2d 2d 1 same)
sph_identity_test(mpi_identity_2d_mid_fluid 2d 2 same --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0])
sph_identity_test(mpi_identity_2d_free_surface 2d 2 same --set decomposition.grid=[1,2] --set decomposition.bounds.y=[1.0])
sph_identity_test(mpi_identity_2d_auto 2d 3 same)
sph_identity_test(mpi_identity_2d_wall_corner 2d 4 same --set decomposition.grid=[2,2] --set decomposition.bounds.x=[0.0] --set decomposition.bounds.y=[0.0])
sph_identity_test(mpi_identity_2d_auto 2d 6 same)
# a boundary inside the floor wall: ghosts on one rank, their interpolation nodes on the other
sph_identity_test(mpi_identity_2d_in_wall 2d 2 same --set decomposition.grid=[1,2] --set decomposition.bounds.y=[-0.05])
# 3D
sph_identity_test(mpi_identity_3d_auto 3d 2 same)
sph_identity_test(mpi_identity_3d_auto 3d 3 same)
sph_identity_test(mpi_identity_3d_mid_fluid 3d 4 same --set decomposition.grid=[2,1,2] --set decomposition.bounds.x=[1.0] --set decomposition.bounds.z=[0.5])
sph_identity_test(mpi_identity_3d_auto 3d 6 same)

# Threads inside a rank (sph-engine run --threads N, issue 15): 2 and 3 threads on one rank, and
# 2 ranks x 2 threads, give the 1-rank 1-thread reference's bits (the reference runs with
# OMP_NUM_THREADS=1, its default). 3-15 s each here.
sph_identity_test(mpi_threads2_2d 2d 1 same --threads 2)
sph_identity_test(mpi_threads3_2d 2d 1 same --threads 3)
sph_identity_test(mpi_threads2_2d_mid_fluid 2d 2 same --threads 2 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0])
sph_identity_test(mpi_threads3_3d 3d 1 same --threads 3)

# Dynamic load balancing keeps the invariant: boundaries move, snapshots stay bitwise identical.
# np2 auto: all the fluid starts in one subdomain; np6: subdomains with no fluid.
set(SPH_LB --set load_balance.interval=5 --set load_balance.tolerance=0.05)
sph_identity_test(mpi_lb_particles_2d 2d 2 same ${SPH_LB} --set load_balance.measure=particles)
sph_identity_test(mpi_lb_particles_initial_2d 2d 4 same ${SPH_LB} --set load_balance.measure=particles --set load_balance.initial=true)
sph_identity_test(mpi_lb_time_2d 2d 3 same ${SPH_LB} --set load_balance.measure=time)
sph_identity_test(mpi_lb_cpu_time_2d 2d 6 same ${SPH_LB} --set load_balance.measure=cpu_time --set load_balance.initial=true)
sph_identity_test(mpi_lb_particles_3d 3d 4 same ${SPH_LB} --set load_balance.measure=particles --set load_balance.initial=true)

# 3D with balancing along all three axes (x columns, y within columns, z within stacks). At this
# spacing the z subdomains are already thinner than the halo width, so the z level must hold them
# (the unit tests move z boundaries); x and y boundaries move.
sph_identity_test(mpi_lb_xyz_3d 3d 8 same ${SPH_LB} --set load_balance.measure=particles --set decomposition.grid=[2,2,2] --set decomposition.bounds.z=[0.3])

# Fluid leaving a column entirely: gravity along +x carries a free block out of the first column
# (x < 0.6) while the balancer checks rarely, so that column runs with no fluid for hundreds of
# steps. The run must stay identical to one rank, and the column must really have emptied.
set(SPH_SETS_sideways ${SPH_SETS_2d} --set time.end=0.5 --set output.snapshot_interval=0.25 --set gravity=[9.81,0]
    --set fluid_blocks.0.min.0=0.3 --set fluid_blocks.0.max.0=1.3)
add_test(NAME mpi_reference_sideways_np1
         COMMAND $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out ${CMAKE_CURRENT_BINARY_DIR}/ref_sideways --quiet ${SPH_SETS_sideways})
set_tests_properties(mpi_reference_sideways_np1 PROPERTIES LABELS mpi FIXTURES_SETUP ref_sideways TIMEOUT 300)
set(out_sideways ${CMAKE_CURRENT_BINARY_DIR}/mpi_lb_column_empties_np3)
add_test(NAME mpi_lb_column_empties_np3
         COMMAND bash -c "\"$0\" \"$@\" && python3 -c 'import json,sys; r=[json.loads(l) for l in open(sys.argv[1])]; e=sum(1 for s in r if s[\"ranks\"][0][\"n_fluid\"]==0); print(e, \"steps with column 0 empty\"); sys.exit(0 if e>100 and r[0][\"ranks\"][0][\"n_fluid\"]>0 else 1)' ${out_sideways}/telemetry.ndjson"
                 ${SPH_IDENTITY} 3 ${SPH_CASES}/dam_break_2d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_sideways ${out_sideways} ${SPH_SETS_sideways}
                 --set decomposition.grid=[3,1] --set decomposition.bounds.x=[0.6,2.6] --set load_balance.measure=particles
                 --set load_balance.interval=200 --set load_balance.tolerance=0.05)
set_tests_properties(mpi_lb_column_empties_np3 PROPERTIES LABELS mpi FIXTURES_REQUIRED ref_sideways TIMEOUT 400
  ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR};EXPECT=same")

# The tests above must be able to fail: each injected fault breaks the invariant.
sph_identity_test(mpi_fault_missing_corner_neighbour 2d 4 differ --set decomposition.grid=[2,2] --set decomposition.bounds.x=[1.0] --set decomposition.bounds.y=[0.5])
set_property(TEST mpi_fault_missing_corner_neighbour_np4 APPEND PROPERTY ENVIRONMENT SPH_TEST_FAULT=no_corner)
sph_identity_test(mpi_fault_thin_halo 2d 2 differ --set decomposition.grid=[1,2] --set decomposition.bounds.y=[-0.05])
set_property(TEST mpi_fault_thin_halo_np2 APPEND PROPERTY ENVIRONMENT SPH_TEST_FAULT=thin_halo)
# The halo is the Verlet radius except near walls, where the nodes of the halo ghosts that a
# rank interpolates itself need more: without that strip, a boundary through the column (across
# the floor) breaks the invariant.
sph_identity_test(mpi_fault_narrow_wall_halo 2d 2 differ --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0])
set_property(TEST mpi_fault_narrow_wall_halo_np2 APPEND PROPERTY ENVIRONMENT SPH_TEST_FAULT=narrow_wall_halo)
sph_identity_test(mpi_fault_lost_migrant 2d 2 differ --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0])
set_property(TEST mpi_fault_lost_migrant_np2 APPEND PROPERTY ENVIRONMENT SPH_TEST_FAULT=lose_migrant)

# One rank failing stops the whole job with a message, never a hang.
add_test(NAME mpi_one_rank_fails_np2
         COMMAND bash -c "out=$(mktemp -d); ! timeout 120 ${SPH_MPIRUN_STR} -np 2 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out $out --quiet --set particle_spacing=0.04 --set time.end=0.2 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0] 2>$out/err; rc=$?; cat $out/err; grep -q 'jumped' $out/err")
set_tests_properties(mpi_one_rank_fails_np2 PROPERTIES LABELS mpi TIMEOUT 150 ENVIRONMENT "SPH_TEST_FAULT=jump")

# summary.json's per-rank communication breakdown adds up to the rank's communication time, and
# each refresh that the step makes shows up in it.
string(REPLACE ";" " " SPH_SETS_2d_STR "${SPH_SETS_2d}")
add_test(NAME mpi_summary_comm_phases_np2
         COMMAND bash -c "out=$(mktemp -d) && ${SPH_MPIRUN_STR} -np 2 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out $out --quiet ${SPH_SETS_2d_STR} --set time.end=0.1 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.0] && python3 ${CMAKE_CURRENT_SOURCE_DIR}/comm_phases.py $out/summary.json 2")
set_tests_properties(mpi_summary_comm_phases_np2 PROPERTIES LABELS mpi TIMEOUT 150)

# The initial balance with e_d = 0 (tests/mpi/lb_initial.py): it stops when its moves come back to a
# split they left, with the best split in place (it used to run all 1,000 iterations and end on
# either side of its oscillation).
add_test(NAME mpi_lb_initial_stops_np2
         COMMAND bash -c "out=$(mktemp -d) && ${SPH_MPIRUN_STR} -np 2 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out $out --quiet --set time.end=0.002 --set output.snapshot_interval=0 --set load_balance.measure=particles --set load_balance.initial=true --set load_balance.tolerance=0 && python3 ${CMAKE_CURRENT_SOURCE_DIR}/lb_initial.py $out/summary.json")
set_tests_properties(mpi_lb_initial_stops_np2 PROPERTIES LABELS mpi TIMEOUT 120)

# The initial balance's direct cut (tests/mpi/lb_cut.py): from the "auto" split, which leaves all
# the 2D column's fluid on rank 0, and from 3D grids split along two axes, one reshuffle balances
# the particle counts to within the default tolerance (0.1), and the iterations stop at once.
add_test(NAME mpi_lb_initial_cut_2d_np2
         COMMAND bash -c "out=$(mktemp -d) && ${SPH_MPIRUN_STR} -np 2 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out $out --quiet --set time.end=0.002 --set output.snapshot_interval=0 --set load_balance.measure=particles --set load_balance.initial=true && python3 ${CMAKE_CURRENT_SOURCE_DIR}/lb_cut.py $out/summary.json 1 0.02")
add_test(NAME mpi_lb_initial_cut_3d_np4
         COMMAND bash -c "out=$(mktemp -d) && ${SPH_MPIRUN_STR} -np 4 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_3d.json --out $out --quiet --set particle_spacing=0.05 --set time.end=0.002 --set output.snapshot_interval=0 --set decomposition.grid=[2,2,1] --set load_balance.measure=particles --set load_balance.initial=true && python3 ${CMAKE_CURRENT_SOURCE_DIR}/lb_cut.py $out/summary.json 1 0.1")
set_tests_properties(mpi_lb_initial_cut_2d_np2 mpi_lb_initial_cut_3d_np4 PROPERTIES LABELS mpi TIMEOUT 120)

# The SPH CPU time where ranks share cores (tests/mpi/sph_cpu.py): 4 ranks on this machine's 2
# cores, against 1 rank.
add_test(NAME mpi_sph_cpu_shared_cores_np4
         COMMAND bash -c "out=$(mktemp -d) && $<TARGET_FILE:sph-engine> run ${SPH_CASES}/still_water_2d.json --out $out/1 --quiet --set time.end=0.2 --set output.snapshot_interval=0 && ${SPH_MPIRUN_STR} -np 4 $<TARGET_FILE:sph-engine> run ${SPH_CASES}/still_water_2d.json --out $out/4 --quiet --set time.end=0.2 --set output.snapshot_interval=0 --set decomposition.grid=[2,2] && python3 ${CMAKE_CURRENT_SOURCE_DIR}/sph_cpu.py $out/1/summary.json $out/4/summary.json")
set_tests_properties(mpi_sph_cpu_shared_cores_np4 PROPERTIES LABELS mpi TIMEOUT 150)

# Checkpoint and restart (tests/mpi/restart.sh): a run with checkpoints is killed (SIGKILL of a
# rank at a step, or inside a checkpoint write), restarted with --restart, and must end bitwise
# identical to the uninterrupted 1-rank run, at the same and at other rank counts.
set(SPH_RESTART ${CMAKE_CURRENT_SOURCE_DIR}/restart.sh)
set(SPH_SETS_restart --set particle_spacing=0.05 --set time.end=0.25 --set output.snapshot_interval=0.05)
add_test(NAME mpi_restart_reference_np1
         COMMAND $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out ${CMAKE_CURRENT_BINARY_DIR}/ref_restart --quiet ${SPH_SETS_restart})
set_tests_properties(mpi_restart_reference_np1 PROPERTIES LABELS mpi FIXTURES_SETUP ref_restart TIMEOUT 300)
# name np mode ref-fixture args...
function(sph_restart_test name np mode fixture)
  add_test(NAME ${name}_np${np} COMMAND ${SPH_RESTART} ${mode} ${ARGN})
  set_tests_properties(${name}_np${np} PROPERTIES LABELS mpi FIXTURES_REQUIRED ${fixture} TIMEOUT 400
    ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR}")
endfunction()
set(ckpt_2d ${SPH_CASES}/dam_break_2d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_restart)
set(ckpt_sets ${SPH_SETS_restart} --set output.checkpoint_interval=0.04)
# killed after step 400 (t = 0.18 s; the last checkpoint is that of step 352, t = 0.16 s)
sph_restart_test(mpi_restart_same 2 identity ref_restart 2 2 400 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_same ${ckpt_sets})
sph_restart_test(mpi_restart_2to1 1 identity ref_restart 2 1 400 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_2to1 ${ckpt_sets})
sph_restart_test(mpi_restart_2to3 3 identity ref_restart 2 3 300 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_2to3 ${ckpt_sets})
# time-measured balancing moves the bounds differently every run; the restart takes them up
sph_restart_test(mpi_restart_lb_time 3 identity ref_restart 3 3 450 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_lb_time ${ckpt_sets}
                 --set load_balance.measure=time --set load_balance.interval=5 --set load_balance.tolerance=0.05)
# 3D, checkpoint on 2 ranks, restart on 3
sph_restart_test(mpi_restart_3d_2to3 3 identity ref_3d 2 3 120 ${SPH_CASES}/dam_break_3d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_3d
                 ${CMAKE_CURRENT_BINARY_DIR}/restart_3d_2to3 ${SPH_SETS_3d} --set output.checkpoint_interval=0.04)
# rank 0 killed with half of its 3rd checkpoint written: the restart takes the 2nd
sph_restart_test(mpi_restart_torn_write 2 identity ref_restart 2 1 checkpoint:3@0 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_torn ${ckpt_sets})
# kill -9 (SIGKILL) of a random rank at random steps or inside a checkpoint write, seeded
sph_restart_test(mpi_restart_kill9_random 3 kill_random ref_restart 16 3 3 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_kill9 ${ckpt_sets})
# a truncated newest checkpoint: the previous one; both corrupt: refused (exit 2), both named
sph_restart_test(mpi_restart_corrupt 2 corrupt ref_restart 2 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_corrupt ${ckpt_sets})
# another spacing or dimension: refused (exit 2) with the JSON path
sph_restart_test(mpi_restart_other_case 1 other_case ref_restart ${SPH_CASES}/dam_break_3d.json ${ckpt_2d}
                 ${CMAKE_CURRENT_BINARY_DIR}/restart_other_case ${ckpt_sets})
# The identity tests can fail: a restart that forgets the maxima the next dt comes from differs.
sph_restart_test(mpi_fault_restart_no_dt_history 2 identity ref_restart 2 2 400 ${ckpt_2d} ${CMAKE_CURRENT_BINARY_DIR}/restart_fault_dt ${ckpt_sets})
set_property(TEST mpi_fault_restart_no_dt_history_np2 APPEND PROPERTY ENVIRONMENT SPH_TEST_FAULT=restart_no_dt_history EXPECT=differ)

# A full disk under the output folder (a small tmpfs): every rank stops together with exit code 4,
# before the snapshot or checkpoint that does not fit or after a failed telemetry write; never a hang.
foreach(mode snapshot telemetry checkpoint)
  foreach(np 1 2)
    add_test(NAME mpi_disk_full_${mode}_np${np}
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/disk_full.sh ${np} ${mode} ${SPH_CASES}/dam_break_2d.json)
    set_tests_properties(mpi_disk_full_${mode}_np${np} PROPERTIES LABELS mpi TIMEOUT 90 SKIP_RETURN_CODE 77
      ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR}")
  endforeach()
endforeach()

# The guards before the run: memory (the 3D dam break at 1 mm), the grid, the bounds and a fixed dt
# refused with exit 2 and their JSON paths by check and by run on 1-3 ranks.
add_test(NAME mpi_resource_guards COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/resource_guards.sh)
set_tests_properties(mpi_resource_guards PROPERTIES LABELS mpi TIMEOUT 120
  ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR};CASES=${SPH_CASES}")

# Moving solids (issue 13): the dam break with a lifted gate, a box moving along a table against
# the flow, a fixed submerged box and a piston standing on the floor inside the column (its foot
# a dry face, geom::wet_faces). Solid ghosts migrate with their solid; their forces
# (gauges.csv gate_fx, ...) are exact sums. Boundaries through the gate (x = 2.06), under the
# boxes, and moving with the balancer.
set(SPH_SETS_solids ${SPH_SETS_2d} --set gate.speed=1.5
    --set "solids=[{\"name\":\"mover\",\"vertices\":[[4.0,0.0],[4.2,0.0],[4.2,0.6],[4.0,0.6]],\"motion\":{\"kind\":\"table\",\"t\":[0,0.3],\"x\":[0,-0.6],\"y\":[0,0.2]}},{\"name\":\"box\",\"box\":{\"lo\":[0.8,0.3],\"hi\":[1.2,0.5]},\"slip\":\"no_slip\"},{\"name\":\"pusher\",\"vertices\":[[0.1,0.0],[0.26,0.0],[0.26,1.2],[0.1,1.2]],\"motion\":{\"kind\":\"piston\",\"height\":0.05,\"period\":0.5,\"depth\":1.0,\"ramp\":0.2}}]")
add_test(NAME mpi_reference_solids_np1
         COMMAND $<TARGET_FILE:sph-engine> run ${SPH_CASES}/dam_break_2d.json --out ${CMAKE_CURRENT_BINARY_DIR}/ref_solids --quiet ${SPH_SETS_solids})
set_tests_properties(mpi_reference_solids_np1 PROPERTIES LABELS mpi FIXTURES_SETUP ref_solids TIMEOUT 300)
function(sph_solid_identity_test name np)
  add_test(NAME ${name}_np${np}
           COMMAND ${SPH_IDENTITY} ${np} ${SPH_CASES}/dam_break_2d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_solids
                   ${CMAKE_CURRENT_BINARY_DIR}/${name}_np${np} ${SPH_SETS_solids} ${ARGN})
  set_tests_properties(${name}_np${np} PROPERTIES LABELS mpi FIXTURES_REQUIRED ref_solids TIMEOUT 400
    ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR};EXPECT=same")
endfunction()
sph_solid_identity_test(mpi_identity_solids_2d 1)
sph_solid_identity_test(mpi_identity_solids_through_gate_2d 2 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[2.06])
sph_solid_identity_test(mpi_identity_solids_auto_2d 3)
sph_solid_identity_test(mpi_identity_solids_under_boxes_2d 4 --set decomposition.grid=[2,2] --set decomposition.bounds.x=[3.9] --set decomposition.bounds.y=[0.4])
sph_solid_identity_test(mpi_lb_solids_particles_2d 3 ${SPH_LB} --set load_balance.measure=particles --set load_balance.initial=true)
sph_solid_identity_test(mpi_lb_solids_time_2d 2 ${SPH_LB} --set load_balance.measure=time)
# Threads with solids (the gather form with the solids' force sums, since 2026-12-24): any thread
# count, with and without ranks, gives the 1 x 1 bits.
sph_solid_identity_test(mpi_threads2_solids_2d 1 --threads 2)
sph_solid_identity_test(mpi_threads3_solids_through_gate_2d 2 --threads 3 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[2.06])

# Free rigid bodies (issue 14): wedge_entry_2d coarse, the wedge (vertical translation only) and a
# free box with all 3 degrees of freedom (thrown in spinning), 40 ms. The fluid's force and torque
# on a body are exact sums reduced over the ranks at each stage, so the bodies' paths, the
# snapshots and gauges.csv (wedge_v, box_omega, box_torque, ...) are bitwise those of 1 rank.
set(SPH_SETS_free --set particle_spacing=0.04 --set time.end=0.04 --set output.snapshot_interval=0.02
    --set output.gauge_interval=0.002
    --set "solids=[{\"name\":\"wedge\",\"vertices\":[[1.5,1.5],[1.75,1.644338],[1.75,1.8],[1.25,1.8],[1.25,1.644338]],\"motion\":{\"kind\":\"free\",\"mass\":241,\"velocity\":[0,-6.15],\"constraints\":[\"x\",\"theta\"]}},{\"name\":\"box\",\"vertices\":[[0.5,1.46],[0.8,1.46],[0.8,1.62],[0.5,1.62]],\"motion\":{\"kind\":\"free\",\"mass\":30,\"inertia\":0.3,\"velocity\":[1.0,-3.0],\"omega\":4.0}}]")
add_test(NAME mpi_reference_free_np1
         COMMAND $<TARGET_FILE:sph-engine> run ${SPH_CASES}/wedge_entry_2d.json --out ${CMAKE_CURRENT_BINARY_DIR}/ref_free --quiet ${SPH_SETS_free})
set_tests_properties(mpi_reference_free_np1 PROPERTIES LABELS mpi FIXTURES_SETUP ref_free TIMEOUT 300)
function(sph_free_identity_test name np)
  add_test(NAME ${name}_np${np}
           COMMAND ${SPH_IDENTITY} ${np} ${SPH_CASES}/wedge_entry_2d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_free
                   ${CMAKE_CURRENT_BINARY_DIR}/${name}_np${np} ${SPH_SETS_free} ${ARGN})
  set_tests_properties(${name}_np${np} PROPERTIES LABELS mpi FIXTURES_REQUIRED ref_free TIMEOUT 400
    ENVIRONMENT "ENGINE=$<TARGET_FILE:sph-engine>;MPIRUN=${SPH_MPIRUN_STR};EXPECT=same")
endfunction()
sph_free_identity_test(mpi_identity_free_2d 1)
# through the wedge's keel (x = 1.5) and under the box, and across the still surface (y = 1.45)
sph_free_identity_test(mpi_identity_free_through_keel_2d 2 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.5])
sph_free_identity_test(mpi_identity_free_auto_2d 3)
sph_free_identity_test(mpi_identity_free_surface_2d 4 --set decomposition.grid=[2,2] --set decomposition.bounds.x=[0.65] --set decomposition.bounds.y=[1.45])
sph_free_identity_test(mpi_lb_free_particles_2d 3 ${SPH_LB} --set load_balance.measure=particles --set load_balance.initial=true)
sph_free_identity_test(mpi_lb_free_time_2d 2 ${SPH_LB} --set load_balance.measure=time)
sph_free_identity_test(mpi_threads2_free_2d 1 --threads 2)
sph_free_identity_test(mpi_threads3_free_through_keel_2d 2 --threads 3 --set decomposition.grid=[2,1] --set decomposition.bounds.x=[1.5])

# The snapshot unit tests adapt to the MPI size: at 2 and 3 ranks the rows are scattered over the
# ranks and exchanged into blocks of ids before the write (io/snapshot.cpp), which 1 rank never does.
foreach(np 2 3)
  add_test(NAME mpi_unit_snapshot_np${np}
           COMMAND ${SPH_MPIRUN} -np ${np} $<TARGET_FILE:sph-unit-tests> --gtest_filter=Snapshot*)
  set_tests_properties(mpi_unit_snapshot_np${np} PROPERTIES LABELS mpi TIMEOUT 120)
endforeach()

# The comm layer's halo and migration plans against a brute-force scan of the whole particle set
# (tests/unit/test_comm_plans.cpp): every particle within the halo width of a rank's box arrives
# there exactly once, refreshes follow a reordered storage, migration owns each particle once.
foreach(np 1 2 3 4)
  add_test(NAME mpi_unit_comm_plans_np${np}
           COMMAND ${SPH_MPIRUN} -np ${np} $<TARGET_FILE:sph-unit-tests> --gtest_filter=CommPlans.*)
  set_tests_properties(mpi_unit_comm_plans_np${np} PROPERTIES LABELS mpi TIMEOUT 120)
endforeach()

# Free bodies (issue 14) across a restart: their state (position, velocity, rotation, last rates) is
# in the checkpoint; checkpoint on 2 ranks, killed after step 200 (t = 0.027 s; the last checkpoint
# at t = 0.02 s), restart on 3: bitwise the uninterrupted 1-rank run.
sph_restart_test(mpi_restart_free_2to3 3 identity ref_free 2 3 200 ${SPH_CASES}/wedge_entry_2d.json ${CMAKE_CURRENT_BINARY_DIR}/ref_free
                 ${CMAKE_CURRENT_BINARY_DIR}/restart_free_2to3 ${SPH_SETS_free} --set output.checkpoint_interval=0.01)
