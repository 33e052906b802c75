//! Input checks shared by every [`Env`](crate::Env) implementation (here and in other crates,
//! e.g. dynode-mujoco), so that the same bad input gives the same [`EnvError`] everywhere.

use crate::env::EnvError;

/// `obs` has `expected` elements.
pub fn observation_len(obs: &[f64], expected: usize) -> Result<(), EnvError> {
    if obs.len() == expected {
        Ok(())
    } else {
        Err(EnvError::ObservationLength {
            expected,
            got: obs.len(),
        })
    }
}

/// An observation to evaluate (reward, termination, drawing): `expected` elements, all finite.
pub fn observation(obs: &[f64], expected: usize) -> Result<(), EnvError> {
    observation_len(obs, expected)?;
    if let Some((index, &value)) = obs.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(EnvError::NonFiniteObservation { index, value });
    }
    Ok(())
}

/// `action` has `expected` elements (finiteness not checked).
pub fn action_len(action: &[f64], expected: usize) -> Result<(), EnvError> {
    if action.len() == expected {
        Ok(())
    } else {
        Err(EnvError::ActionLength {
            expected,
            got: action.len(),
        })
    }
}

/// The arguments of [`Env::reward`](crate::Env::reward): both observations `obs_dim` long, the
/// action `act_dim` long, all finite (the action is the raw one: out of range is fine, NaN is
/// not).
pub fn transition(
    obs: &[f64],
    action: &[f64],
    next_obs: &[f64],
    obs_dim: usize,
    act_dim: usize,
) -> Result<(), EnvError> {
    observation(obs, obs_dim)?;
    observation(next_obs, obs_dim)?;
    self::action(action, act_dim)
}

/// An action to apply: `expected` elements, all finite.
pub fn action(action: &[f64], expected: usize) -> Result<(), EnvError> {
    action_len(action, expected)?;
    if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
        return Err(EnvError::NonFiniteAction { index, value });
    }
    Ok(())
}

/// A solver state ([`crate::Env::solver_state`]) of `expected` finite values.
pub fn solver_state(solver: &[f64], expected: usize) -> Result<(), EnvError> {
    if solver.len() != expected || solver.iter().any(|v| !v.is_finite()) {
        return Err(EnvError::SolverState {
            expected,
            got: solver.len(),
        });
    }
    Ok(())
}

/// A physics state to set: `expected` elements, all finite.
pub fn state(state: &[f64], expected: usize) -> Result<(), EnvError> {
    if state.len() != expected {
        return Err(EnvError::StateLength {
            expected,
            got: state.len(),
        });
    }
    if let Some((index, &value)) = state.iter().enumerate().find(|(_, a)| !a.is_finite()) {
        return Err(EnvError::NonFiniteState { index, value });
    }
    Ok(())
}
