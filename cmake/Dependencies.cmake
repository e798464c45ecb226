# Every find_package of mgps, in one place. All come from Debian packages (scripts/install-deps.sh).
find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d flann)
find_package(nlohmann_json 3 REQUIRED)
find_package(GTest REQUIRED)
find_package(Ceres REQUIRED)
find_package(OpenImageIO REQUIRED)
# Debian's GeographicLib ships only a find module.
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib)
find_package(GeographicLib REQUIRED)
# FLANN through pkg-config; it needs lz4.
find_package(PkgConfig REQUIRED)
pkg_check_modules(FLANN REQUIRED IMPORTED_TARGET flann)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)
# libdeflate (whole-buffer inflate) for the fast PNG reader.
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)
