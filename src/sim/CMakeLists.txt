find_package(ZLIB REQUIRED)
target_link_libraries(pace_base PUBLIC ZLIB::ZLIB)
target_sources(pace_base PRIVATE
  action_source.cpp
  collect.cpp
  episode_recorder.cpp
  episode_runner.cpp
  env.cpp
  expert.cpp
  png.cpp
  renderer.cpp
  replay.cpp
  rollout_video.cpp
  scene.cpp
  task.cpp
  vec_env.cpp
  video.cpp
  world.cpp
  tasks/tasks.cpp
  tasks/basket_and_plate/basket_and_plate.cpp
  tasks/basket_red_blue/basket_red_blue.cpp
  tasks/basket_then_stove/basket_then_stove.cpp
  tasks/drawer_open_place/drawer_open_place.cpp
  tasks/drawer_open_place_close/drawer_open_place_close.cpp
  tasks/drawer_place_close/drawer_place_close.cpp
  tasks/plates_left_right/plates_left_right.cpp
  tasks/stack_three/stack_three.cpp
  tasks/stove_pot/stove_pot.cpp
  tasks/stove_pot_plate/stove_pot_plate.cpp)
