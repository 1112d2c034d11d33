# UI tests (ctest label `ui`): the web page in Debian's headless Chromium, driven by
# playwright-core (service/web/node_modules), against a real sph-service and the real engine.
# ui.build_page builds service/web/dist (npm ci first when node_modules is missing).
find_program(SPH_NODE node)
find_program(SPH_NPM npm)
if(NOT SPH_NODE OR NOT SPH_NPM)
  message(STATUS "ui tests: node/npm not found (deploy/setup.sh installs them); not registered")
  return()
endif()
set(SPH_WEB_DIR ${PROJECT_SOURCE_DIR}/service/web)

add_test(NAME ui.build_page
  COMMAND sh -c "test -d node_modules/playwright-core -a -d node_modules/echarts || ${SPH_NPM} ci --no-audit --no-fund; ${SPH_NPM} run build"
  WORKING_DIRECTORY ${SPH_WEB_DIR})
set_tests_properties(ui.build_page PROPERTIES LABELS ui FIXTURES_SETUP sph_ui_page TIMEOUT 120)

foreach(name case-view bad-case first-load failed-case access live-gauges phone cancel compare snapshot-100k keyboard resume solids wedge)
  add_test(NAME ui.${name} COMMAND ${SPH_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/ui_test.mjs ${name})
  set_tests_properties(ui.${name} PROPERTIES
    LABELS ui FIXTURES_REQUIRED sph_ui_page TIMEOUT 90 SKIP_RETURN_CODE 77
    ENVIRONMENT "SPH_SERVICE_BIN=$<TARGET_FILE:sph-service>;SPH_ENGINE=${SPH_ENGINE};SPH_SOURCE_DIR=${PROJECT_SOURCE_DIR};SPH_WEB_DIR=${SPH_WEB_DIR};SPH_UI_OUT=${CMAKE_CURRENT_BINARY_DIR}")
endforeach()
