// The record-and-identify half of CALIBRATE and of TRIM's verification: collect the free
// vibration after a release into a preallocated record, then identify it on a worker
// thread (tens of ms) while the loop keeps the electrodes where the procedure wants them.
#pragma once

#include <future>

#include <Eigen/Dense>

#include "gyro/identification/identification.hpp"

namespace gyro {

// A record of the deflection, one sample per control period.  Preallocated at configure;
// start() and add() are real-time safe.
class RecordPhase {
 public:
  RecordPhase(double record_s, double fs_Hz);
  void start();                          // empty the record (a release just happened)
  bool add(const Eigen::Vector2d& q_m);  // true once the record is complete
  const Record& record() const { return rec_; }

 private:
  Record rec_;
  long want_;
};

// The identification worker (identify_precise with the rotation rate estimated, since the
// device may turn while it is calibrated).  start() copies the record and starts a thread:
// the one allocation of a calibration, once per identification, not per period.
// poll() never throws: the worker turns a failed fit into a status.
class IdentificationJob {
 public:
  enum class Poll { Pending, Ready, Failed };
  IdentificationJob() = default;
  IdentificationJob(const IdentificationJob&) = delete;
  IdentificationJob& operator=(const IdentificationJob&) = delete;
  ~IdentificationJob();  // waits for a running worker

  void start(const Record& r, double m_kg, double kn_nominal_N_per_m);
  // Lockstep (device time stops while we do not answer): block until the worker is done,
  // so a run is deterministic; `waited` is then set.  Realtime: never blocks.
  Poll poll(bool lockstep, bool& waited);
  const Identified& result() const { return result_; }

 private:
  struct Outcome {
    Identified id;
    bool ok = false;
  };
  std::future<Outcome> job_;
  Identified result_;
};

}  // namespace gyro
