# drivers/: what touches the outside world's formats.  Neither library knows anything of
# gyroscopes beyond the frame layout; neither links Eigen.
add_subdirectory(params)
add_subdirectory(bus)
