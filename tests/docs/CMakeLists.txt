# The user documentation against the repository it documents (tests/docs/check_docs.py): the
# README's length and wording, the links of README.md and docs/*.md, and the layer tables
# against src/'s folders and includes. A Python script, not a C++ program: it reads text only.
find_program(PACE_PYTHON3 python3)
if(PACE_PYTHON3)
  add_test(NAME test_docs COMMAND ${PACE_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/check_docs.py ${CMAKE_SOURCE_DIR})
  add_test(NAME test_docs_selftest COMMAND ${PACE_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/check_docs.py --self-test)
  set_tests_properties(test_docs test_docs_selftest PROPERTIES TIMEOUT 60)
else()
  message(WARNING "python3 not found: tests/docs (README and docs/ checks) not registered")
endif()
