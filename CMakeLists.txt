cmake_minimum_required(VERSION 3.22)
project(mvhr VERSION 0.1.0 LANGUAGES CXX)

# ---- options -------------------------------------------------------------------------------------------------
option(MVHR_WERROR "Treat warnings as errors" ON)
option(MVHR_NATIVE "Tune for the build machine (-march=native)" ON)
option(MVHR_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(MVHR_BUILD_TESTS "Build the GoogleTest suites" ON)
option(MVHR_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(MVHR_MPI "Data-parallel training and inference over MPI (mpirun, srun) when an MPI library is found" ON)
option(MVHR_FUZZ "Build the libFuzzer harnesses in tests/fuzz (clang only; every target gets coverage counters)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# ---- dependencies (Debian packages, see scripts/install-deps.sh) ----------------------------------------------
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(ZLIB REQUIRED)
find_package(nlohmann_json 3.11 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(OpenEXR 3 REQUIRED)
find_package(Ceres 2 REQUIRED)
find_package(Threads REQUIRED)
set(MVHR_WITH_MPI OFF)
if(MVHR_MPI)
  set(MPI_CXX_SKIP_MPICXX ON)  # the C API only; not the deprecated C++ bindings
  find_package(MPI COMPONENTS CXX)
  if(MPI_CXX_FOUND)
    set(MVHR_WITH_MPI ON)
  else()
    message(STATUS "MPI not found (Debian: libopenmpi-dev): mvhr runs in one process")
  endif()
endif()

# ---- flags shared by every target ------------------------------------------------------------------------------
add_library(mvhr_flags INTERFACE)
# Warnings apply to mvhr's own sources only, not to projects that use the installed package.
target_compile_options(mvhr_flags INTERFACE $<BUILD_INTERFACE:-Wall -Wextra -Wno-unknown-pragmas>)
if(MVHR_WERROR)
  target_compile_options(mvhr_flags INTERFACE $<BUILD_INTERFACE:-Werror>)
endif()
if(MVHR_NATIVE)
  # Also for users of the installed package: Eigen's alignment (and so the layout of mvhr's types) depends on the
  # instruction set, so code that includes mvhr's headers must be compiled for the same one.
  target_compile_options(mvhr_flags INTERFACE -march=native)
  # GCC 12 reports false -W(maybe-)uninitialized inside its own avx512fintrin.h when Eigen's AVX-512 kernels
  # are inlined (GCC bug 105593, fixed in GCC 13). Only then are these two warnings turned off.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(mvhr_flags INTERFACE -Wno-uninitialized -Wno-maybe-uninitialized)
  endif()
endif()
if(MVHR_SANITIZE)
  target_compile_options(mvhr_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer
                                              -fno-sanitize-recover=undefined)
  target_link_options(mvhr_flags INTERFACE -fsanitize=address,undefined)
endif()
if(MVHR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "MVHR_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  target_compile_options(mvhr_flags INTERFACE -fsanitize=fuzzer-no-link)
endif()
# Headers include each other as "util/log.h"; installed, they live in include/mvhr/<module>/, so a user writes
# #include <mvhr/util/log.h> (include/) and mvhr's own includes resolve through include/mvhr.
target_include_directories(mvhr_flags INTERFACE $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
                                                $<INSTALL_INTERFACE:include> $<INSTALL_INTERFACE:include/mvhr>)

# mvhr_module(<name> [DEPS targets...]): a static library from <name>/*.cc.
function(mvhr_module name)
  cmake_parse_arguments(M "" "" "DEPS" ${ARGN})
  file(GLOB srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/${name}/*.cc)
  if(srcs)
    add_library(mvhr_${name} STATIC ${srcs})
    target_link_libraries(mvhr_${name} PUBLIC mvhr_flags ${M_DEPS})
  else()  # header-only so far
    add_library(mvhr_${name} INTERFACE)
    target_link_libraries(mvhr_${name} INTERFACE mvhr_flags ${M_DEPS})
  endif()
endfunction()

# Dependency direction (docs/architecture.md): util <- autodiff <- geom <- (splat, fusion, contrastive, smpl) <- scene <- eval
# <- train <- report <- apps.
mvhr_module(util DEPS nlohmann_json::nlohmann_json ZLIB::ZLIB Threads::Threads OpenMP::OpenMP_CXX Eigen3::Eigen)
if(MVHR_WITH_MPI)
  target_link_libraries(mvhr_util PUBLIC MPI::MPI_CXX)
  set_source_files_properties(${PROJECT_SOURCE_DIR}/util/mpi.cc PROPERTIES COMPILE_DEFINITIONS MVHR_HAVE_MPI)
endif()
mvhr_module(autodiff DEPS mvhr_util Eigen3::Eigen)
# sqrt without errno, so that the optimisers' update loops vectorise (the results are the same: sqrt is exact).
set_source_files_properties(${PROJECT_SOURCE_DIR}/autodiff/optim.cc PROPERTIES COMPILE_OPTIONS -fno-math-errno)
mvhr_module(geom DEPS mvhr_autodiff)
mvhr_module(splat DEPS mvhr_geom)
mvhr_module(smpl DEPS mvhr_geom Ceres::ceres)
mvhr_module(fusion DEPS mvhr_geom Ceres::ceres)
mvhr_module(contrastive DEPS mvhr_autodiff)
mvhr_module(scene DEPS mvhr_geom mvhr_smpl ${OpenCV_LIBS} OpenEXR::OpenEXR)
mvhr_module(eval DEPS mvhr_scene Ceres::ceres)
set(MVHR_GENERATED_DIR ${CMAKE_BINARY_DIR}/generated)
mvhr_module(viewer DEPS mvhr_eval mvhr_splat ${OpenCV_LIBS})
# The viewer's page parts, compiled in (cmake/embed_text.cmake); three.js is read at run time from libjs-three.
set(MVHR_THREE_DIR /usr/share/javascript/three CACHE PATH
    "Folder of three.min.js and examples/js/controls/OrbitControls.js for mvhr view (Debian: libjs-three)")
set(viewer_assets kViewerCss=${PROJECT_SOURCE_DIR}/viewer/assets/viewer.css
                  kViewerErrorsJs=${PROJECT_SOURCE_DIR}/viewer/assets/errors.js
                  kViewerBodyHtml=${PROJECT_SOURCE_DIR}/viewer/assets/body.html
                  kViewerJs=${PROJECT_SOURCE_DIR}/viewer/assets/viewer.js)
set(viewer_asset_files ${viewer_assets})
list(TRANSFORM viewer_asset_files REPLACE "^[^=]*=" "")
add_custom_command(OUTPUT ${MVHR_GENERATED_DIR}/mvhr_viewer_assets.h
                   COMMAND ${CMAKE_COMMAND} -DOUT=${MVHR_GENERATED_DIR}/mvhr_viewer_assets.h "-DINPUTS=${viewer_assets}"
                           -P ${PROJECT_SOURCE_DIR}/cmake/embed_text.cmake
                   DEPENDS ${viewer_asset_files} ${PROJECT_SOURCE_DIR}/cmake/embed_text.cmake
                   COMMENT "embedding the viewer's page parts" VERBATIM)
add_custom_target(mvhr_viewer_assets DEPENDS ${MVHR_GENERATED_DIR}/mvhr_viewer_assets.h)
add_dependencies(mvhr_viewer mvhr_viewer_assets)
set_source_files_properties(${PROJECT_SOURCE_DIR}/viewer/page.cc PROPERTIES INCLUDE_DIRECTORIES ${MVHR_GENERATED_DIR}
                            COMPILE_DEFINITIONS "MVHR_THREE_DIR_DEFAULT=\"${MVHR_THREE_DIR}\"")
mvhr_module(train DEPS mvhr_eval mvhr_fusion mvhr_contrastive mvhr_splat mvhr_viewer yaml-cpp)
mvhr_module(report DEPS mvhr_train)
# The source revision, for provenance.json: re-read at every build (cmake/git_revision.cmake), so a binary names
# the commit it was built from, with "-dirty" when the tracked files had changes.
add_custom_target(mvhr_git_revision
                  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${MVHR_GENERATED_DIR}/mvhr_git_revision.h
                          -P ${PROJECT_SOURCE_DIR}/cmake/git_revision.cmake
                  BYPRODUCTS ${MVHR_GENERATED_DIR}/mvhr_git_revision.h
                  COMMENT "git revision for provenance.json" VERBATIM)
add_dependencies(mvhr_train mvhr_git_revision)
set_source_files_properties(${PROJECT_SOURCE_DIR}/train/run_dir.cc PROPERTIES
                            INCLUDE_DIRECTORIES ${MVHR_GENERATED_DIR})

# Benchmark cases shared by `mvhr bench` and the Google Benchmark programs.
file(GLOB bench_case_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/*/*_cases.cc)
add_library(mvhr_bench_cases STATIC ${bench_case_srcs} bench/bench_util.cc bench/alloc_counter.cc)
if(MVHR_SANITIZE)  # the sanitizers interpose malloc themselves
  target_compile_definitions(mvhr_bench_cases PRIVATE MVHR_NO_ALLOC_COUNTER)
endif()
target_link_libraries(mvhr_bench_cases PUBLIC mvhr_geom mvhr_smpl mvhr_splat mvhr_train)

file(GLOB app_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/apps/*.cc)
list(FILTER app_srcs EXCLUDE REGEX ".*/main\\.cc$")
if(app_srcs AND EXISTS ${PROJECT_SOURCE_DIR}/apps/main.cc)
  add_library(mvhr_apps STATIC ${app_srcs})
  target_link_libraries(mvhr_apps PUBLIC mvhr_report mvhr_train mvhr_smpl mvhr_splat mvhr_bench_cases ${OpenCV_LIBS}
                                         OpenEXR::OpenEXR)
  add_executable(mvhr apps/main.cc)
  target_link_libraries(mvhr PRIVATE mvhr_apps)
endif()

# ---- install: the binary, the libraries, the headers and a CMake package (find_package(mvhr)) -------------------
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
set(mvhr_modules util autodiff geom splat smpl fusion contrastive scene eval viewer train report)
# mvhr::mvhr: every module (report depends on all of them).
add_library(mvhr_all INTERFACE)
target_link_libraries(mvhr_all INTERFACE mvhr_report)
set_target_properties(mvhr_all PROPERTIES EXPORT_NAME mvhr)
set(mvhr_export_targets mvhr_flags mvhr_all)
foreach(m ${mvhr_modules})
  set_target_properties(mvhr_${m} PROPERTIES EXPORT_NAME ${m})  # mvhr::util, mvhr::geom, ...
  list(APPEND mvhr_export_targets mvhr_${m})
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/${m}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/mvhr/${m}
          FILES_MATCHING PATTERN "*.h")
endforeach()
set_target_properties(mvhr_flags PROPERTIES EXPORT_NAME flags)
install(TARGETS ${mvhr_export_targets} EXPORT mvhrTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
if(TARGET mvhr)
  install(TARGETS mvhr RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
install(FILES ${PROJECT_SOURCE_DIR}/LICENSE ${PROJECT_SOURCE_DIR}/CITATION.cff DESTINATION ${CMAKE_INSTALL_DATADIR}/doc/mvhr)
set(mvhr_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/mvhr)
install(EXPORT mvhrTargets NAMESPACE mvhr:: DESTINATION ${mvhr_cmake_dir})
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/mvhrConfig.cmake.in ${PROJECT_BINARY_DIR}/mvhrConfig.cmake
                              INSTALL_DESTINATION ${mvhr_cmake_dir})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/mvhrConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/mvhrConfig.cmake ${PROJECT_BINARY_DIR}/mvhrConfigVersion.cmake
        DESTINATION ${mvhr_cmake_dir})
set(MVHR_PC_MPI_LIBS "")
if(MVHR_WITH_MPI)
  list(JOIN MPI_CXX_LIBRARIES " " MVHR_PC_MPI_LIBS)
endif()
configure_file(${PROJECT_SOURCE_DIR}/cmake/mvhr.pc.in ${PROJECT_BINARY_DIR}/mvhr.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/mvhr.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# ---- tests ------------------------------------------------------------------------------------------------------
if(MVHR_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # One test program per module: tests/<module>/*_test.cc.
  function(mvhr_test module)
    cmake_parse_arguments(T "" "" "DEPS" ${ARGN})
    file(GLOB srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/${module}/*.cc)
    if(srcs)
      add_executable(test_${module} ${srcs})
      target_link_libraries(test_${module} PRIVATE ${T_DEPS} GTest::gtest GTest::gmock GTest::gtest_main)
      gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${module}
                           ENVIRONMENT "MVHR_SOURCE_DIR=${PROJECT_SOURCE_DIR};MVHR_BINARY=${PROJECT_BINARY_DIR}/mvhr")
    endif()
  endfunction()
  mvhr_test(util DEPS mvhr_util)
  mvhr_test(autodiff DEPS mvhr_autodiff)
  mvhr_test(geom DEPS mvhr_geom)
  mvhr_test(splat DEPS mvhr_splat)
  mvhr_test(smpl DEPS mvhr_smpl)
  mvhr_test(fusion DEPS mvhr_fusion)
  mvhr_test(contrastive DEPS mvhr_contrastive)
  mvhr_test(scene DEPS mvhr_scene)
  mvhr_test(eval DEPS mvhr_eval)
  mvhr_test(viewer DEPS mvhr_viewer)
  mvhr_test(train DEPS mvhr_train)
  mvhr_test(learning DEPS mvhr_train)  # each stage learns (tens of seconds each): ctest -LE learning skips them
  mvhr_test(report DEPS mvhr_report)
  if(TARGET mvhr)
    mvhr_test(apps DEPS mvhr_apps)
    # Data-parallel runs under mpirun -np 2 (tests/mpi); only in a build with MPI.
    if(MVHR_WITH_MPI)
      mvhr_test(mpi DEPS mvhr_apps)
      target_compile_definitions(test_mpi PRIVATE MVHR_MPIEXEC="${MPIEXEC_EXECUTABLE}")
    elseif(MVHR_MPI)
      message(WARNING "MVHR_MPI is on but no MPI library was found (Debian: libopenmpi-dev, installed by "
                      "scripts/install-deps.sh): the data-parallel tests (tests/mpi) are not built")
    endif()
  endif()
  # Fuzz harnesses (tests/fuzz/fuzz_*.cc): with MVHR_FUZZ, libFuzzer programs (scripts/fuzz.sh runs them); in every
  # build, <name>_replay re-runs the kept corpus and the regression inputs (tests/fuzz/{corpus,regressions}/<name>).
  file(GLOB fuzz_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tests/fuzz/fuzz_*.cc)
  foreach(src ${fuzz_srcs})
    get_filename_component(fname ${src} NAME_WE)
    string(REGEX REPLACE "^fuzz_" "" fshort ${fname})
    if(MVHR_FUZZ)
      add_executable(${fname} ${src})
      target_link_options(${fname} PRIVATE -fsanitize=fuzzer)
      set(freplay ${fname})
      set(fargs -runs=0)
    else()
      add_executable(${fname}_replay ${src} ${PROJECT_SOURCE_DIR}/tests/fuzz/replay_main.cc)
      set(freplay ${fname}_replay)
      set(fargs)
    endif()
    target_link_libraries(${freplay} PRIVATE mvhr_train ZLIB::ZLIB)
    set(fdirs)
    foreach(kind corpus regressions)
      if(EXISTS ${PROJECT_SOURCE_DIR}/tests/fuzz/${kind}/${fshort})
        list(APPEND fdirs ${PROJECT_SOURCE_DIR}/tests/fuzz/${kind}/${fshort})
      endif()
    endforeach()
    if(fdirs)
      add_test(NAME fuzz.${fshort} COMMAND ${freplay} ${fargs} ${fdirs})
      set_tests_properties(fuzz.${fshort} PROPERTIES LABELS fuzz TIMEOUT 300)
    endif()
  endforeach()
  # The installed package from a project outside this tree (tests/install): cmake --install into a temporary
  # prefix, then find_package(mvhr) and a call into it.
  if(TARGET mvhr)
    add_test(NAME install.find_package
             COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                     -DCXX=${CMAKE_CXX_COMPILER} -P ${PROJECT_SOURCE_DIR}/tests/install/run_install_test.cmake)
    set_tests_properties(install.find_package PROPERTIES LABELS install TIMEOUT 600)
  endif()
  # The dataset converters (scripts/convert_*.py) on fixtures in the real layouts, and the backbone exporter's core. They need the Debian python3 with
  # python3-numpy and python3-opencv; a pyenv or venv python3 earlier in PATH usually has neither.
  set(MVHR_PYTHON3 /usr/bin/python3 CACHE FILEPATH "python3 with numpy and cv2, for tests/scripts")
  # The viewer's page in headless Chromium (tests/browser): Debian chromium + chromium-driver, numpy, cv2.
  if(TARGET mvhr)
    add_test(NAME browser.viewer COMMAND ${MVHR_PYTHON3} ${PROJECT_SOURCE_DIR}/tests/browser/viewer_browser_test.py)
    set_tests_properties(browser.viewer PROPERTIES LABELS browser TIMEOUT 600
                         ENVIRONMENT "MVHR_SOURCE_DIR=${PROJECT_SOURCE_DIR};MVHR_BINARY=${PROJECT_BINARY_DIR}/mvhr")
  endif()
  foreach(script convert_egohumans convert_ocmotion export_backbone)
    add_test(NAME scripts.${script} COMMAND ${MVHR_PYTHON3} ${PROJECT_SOURCE_DIR}/tests/scripts/${script}_test.py)
    set_tests_properties(scripts.${script} PROPERTIES LABELS scripts TIMEOUT 600
                         ENVIRONMENT "MVHR_SOURCE_DIR=${PROJECT_SOURCE_DIR};MVHR_BINARY=${PROJECT_BINARY_DIR}/mvhr")
  endforeach()
endif()

# ---- benchmarks -------------------------------------------------------------------------------------------------
if(MVHR_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB bench_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/bench/*/*_benchmark.cc)
  foreach(src ${bench_srcs})
    get_filename_component(bname ${src} NAME_WE)
    add_executable(${bname} ${src})
    target_link_libraries(${bname} PRIVATE mvhr_bench_cases benchmark::benchmark)
  endforeach()
endif()
