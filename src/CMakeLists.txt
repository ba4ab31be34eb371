# One list per layer (design doc, "Layers"). Torch-free layers go to pace_base, learning
# layers to pace_learning. A layer adds its files in its own CMakeLists.txt.
add_subdirectory(core)
add_subdirectory(data)
add_subdirectory(targets)
foreach(layer sim nn critic credit policy eval loop report dist)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/CMakeLists.txt)
    add_subdirectory(${layer})
  endif()
endforeach()
