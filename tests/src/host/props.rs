//! Host property sets and the property suite.

use openfx_sys as ofx;
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::sync::Mutex;

use super::stat;

/// One property value.
#[derive(Clone, Debug)]
pub enum Value {
    Ptr(usize),
    Str(CString),
    Double(f64),
    Int(i32),
}

/// A property set: name → values. Handles are `*mut PropSet`.
#[derive(Debug, Default)]
pub struct PropSet {
    map: Mutex<HashMap<String, Vec<Value>>>,
}

impl Clone for PropSet {
    fn clone(&self) -> Self {
        PropSet {
            map: Mutex::new(self.map.lock().unwrap().clone()),
        }
    }
}

impl PropSet {
    /// Handle for the plugin.
    pub fn handle(&self) -> ofx::OfxPropertySetHandle {
        (self as *const PropSet).cast_mut().cast()
    }

    /// Set `name[i]`.
    pub fn set(&self, name: &str, i: usize, v: Value) {
        let mut m = self.map.lock().unwrap();
        let e = m.entry(name.to_string()).or_default();
        if e.len() <= i {
            e.resize(i + 1, Value::Int(0));
        }
        e[i] = v;
    }

    /// `name[i]`.
    pub fn get(&self, name: &str, i: usize) -> Option<Value> {
        self.map.lock().unwrap().get(name)?.get(i).cloned()
    }

    /// Set a string.
    pub fn set_str(&self, name: &[u8], v: &str) {
        self.set(key(name), 0, Value::Str(CString::new(v).unwrap()));
    }

    /// Set ints.
    pub fn set_ints(&self, name: &[u8], v: &[i32]) {
        for (i, &x) in v.iter().enumerate() {
            self.set(key(name), i, Value::Int(x));
        }
    }

    /// Set doubles.
    pub fn set_doubles(&self, name: &[u8], v: &[f64]) {
        for (i, &x) in v.iter().enumerate() {
            self.set(key(name), i, Value::Double(x));
        }
    }

    /// String `name[i]`, if set.
    pub fn str(&self, name: &str, i: usize) -> Option<String> {
        match self.get(name, i)? {
            Value::Str(s) => Some(s.to_string_lossy().into_owned()),
            _ => None,
        }
    }

    /// All strings of `name`.
    pub fn strs(&self, name: &str) -> Vec<String> {
        (0..self.dim(name))
            .filter_map(|i| self.str(name, i))
            .collect()
    }

    /// Int `name[i]`, if set.
    pub fn int(&self, name: &str, i: usize) -> Option<i32> {
        match self.get(name, i)? {
            Value::Int(v) => Some(v),
            _ => None,
        }
    }

    /// Double `name[i]`, if set.
    pub fn double(&self, name: &str, i: usize) -> Option<f64> {
        match self.get(name, i)? {
            Value::Double(v) => Some(v),
            Value::Int(v) => Some(v as f64),
            _ => None,
        }
    }

    /// Number of values of `name`.
    pub fn dim(&self, name: &str) -> usize {
        self.map.lock().unwrap().get(name).map_or(0, |v| v.len())
    }

    /// Remove every value.
    pub fn clear(&self) {
        self.map.lock().unwrap().clear();
    }
}

/// An OFX name constant as a map key.
pub fn key(name: &[u8]) -> &str {
    CStr::from_bytes_with_nul(name).unwrap().to_str().unwrap()
}

unsafe fn ps<'a>(h: ofx::OfxPropertySetHandle) -> &'a PropSet {
    &*h.cast::<PropSet>()
}

unsafe fn name<'a>(p: *const c_char) -> &'a str {
    CStr::from_ptr(p).to_str().unwrap()
}

unsafe extern "C" fn set_pointer(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *mut c_void,
) -> ofx::OfxStatus {
    ps(h).set(name(p), i as usize, Value::Ptr(v as usize));
    stat::OK
}
unsafe extern "C" fn set_string(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *const c_char,
) -> ofx::OfxStatus {
    ps(h).set(name(p), i as usize, Value::Str(CStr::from_ptr(v).into()));
    stat::OK
}
unsafe extern "C" fn set_double(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: f64,
) -> ofx::OfxStatus {
    ps(h).set(name(p), i as usize, Value::Double(v));
    stat::OK
}
unsafe extern "C" fn set_int(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: c_int,
) -> ofx::OfxStatus {
    ps(h).set(name(p), i as usize, Value::Int(v));
    stat::OK
}
unsafe extern "C" fn set_pointer_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *const *mut c_void,
) -> ofx::OfxStatus {
    for i in 0..n as usize {
        set_pointer(h, p, i as c_int, *v.add(i));
    }
    stat::OK
}
unsafe extern "C" fn set_string_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *const *const c_char,
) -> ofx::OfxStatus {
    for i in 0..n as usize {
        set_string(h, p, i as c_int, *v.add(i));
    }
    stat::OK
}
unsafe extern "C" fn set_double_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *const f64,
) -> ofx::OfxStatus {
    for i in 0..n as usize {
        set_double(h, p, i as c_int, *v.add(i));
    }
    stat::OK
}
unsafe extern "C" fn set_int_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *const c_int,
) -> ofx::OfxStatus {
    for i in 0..n as usize {
        set_int(h, p, i as c_int, *v.add(i));
    }
    stat::OK
}

unsafe fn lookup(h: ofx::OfxPropertySetHandle, p: *const c_char, i: c_int) -> Option<Value> {
    ps(h).get(name(p), i as usize)
}

unsafe extern "C" fn get_pointer(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *mut *mut c_void,
) -> ofx::OfxStatus {
    match lookup(h, p, i) {
        Some(Value::Ptr(x)) => {
            *v = x as *mut c_void;
            stat::OK
        }
        Some(_) => stat::ERR_VALUE,
        None => stat::ERR_UNKNOWN,
    }
}
unsafe extern "C" fn get_string(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *mut *mut c_char,
) -> ofx::OfxStatus {
    // The string stays owned by the set: point into the stored CString.
    let m = ps(h).map.lock().unwrap();
    match m.get(name(p)).and_then(|e| e.get(i as usize)) {
        Some(Value::Str(s)) => {
            *v = s.as_ptr().cast_mut();
            stat::OK
        }
        Some(_) => stat::ERR_VALUE,
        None => stat::ERR_UNKNOWN,
    }
}
unsafe extern "C" fn get_double(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *mut f64,
) -> ofx::OfxStatus {
    match lookup(h, p, i) {
        Some(Value::Double(x)) => {
            *v = x;
            stat::OK
        }
        Some(_) => stat::ERR_VALUE,
        None => stat::ERR_UNKNOWN,
    }
}
unsafe extern "C" fn get_int(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    i: c_int,
    v: *mut c_int,
) -> ofx::OfxStatus {
    match lookup(h, p, i) {
        Some(Value::Int(x)) => {
            *v = x;
            stat::OK
        }
        Some(_) => stat::ERR_VALUE,
        None => stat::ERR_UNKNOWN,
    }
}
unsafe extern "C" fn get_pointer_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *mut *mut c_void,
) -> ofx::OfxStatus {
    for i in 0..n {
        let s = get_pointer(h, p, i, v.add(i as usize));
        if s != stat::OK {
            return s;
        }
    }
    stat::OK
}
unsafe extern "C" fn get_string_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *mut *mut c_char,
) -> ofx::OfxStatus {
    for i in 0..n {
        let s = get_string(h, p, i, v.add(i as usize));
        if s != stat::OK {
            return s;
        }
    }
    stat::OK
}
unsafe extern "C" fn get_double_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *mut f64,
) -> ofx::OfxStatus {
    for i in 0..n {
        let s = get_double(h, p, i, v.add(i as usize));
        if s != stat::OK {
            return s;
        }
    }
    stat::OK
}
unsafe extern "C" fn get_int_n(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: c_int,
    v: *mut c_int,
) -> ofx::OfxStatus {
    for i in 0..n {
        let s = get_int(h, p, i, v.add(i as usize));
        if s != stat::OK {
            return s;
        }
    }
    stat::OK
}
unsafe extern "C" fn reset(h: ofx::OfxPropertySetHandle, p: *const c_char) -> ofx::OfxStatus {
    ps(h).map.lock().unwrap().remove(name(p));
    stat::OK
}
unsafe extern "C" fn get_dimension(
    h: ofx::OfxPropertySetHandle,
    p: *const c_char,
    n: *mut c_int,
) -> ofx::OfxStatus {
    *n = ps(h).dim(name(p)) as c_int;
    stat::OK
}

/// The property suite.
pub static SUITE: ofx::OfxPropertySuiteV1 = ofx::OfxPropertySuiteV1 {
    propSetPointer: Some(set_pointer),
    propSetString: Some(set_string),
    propSetDouble: Some(set_double),
    propSetInt: Some(set_int),
    propSetPointerN: Some(set_pointer_n),
    propSetStringN: Some(set_string_n),
    propSetDoubleN: Some(set_double_n),
    propSetIntN: Some(set_int_n),
    propGetPointer: Some(get_pointer),
    propGetString: Some(get_string),
    propGetDouble: Some(get_double),
    propGetInt: Some(get_int),
    propGetPointerN: Some(get_pointer_n),
    propGetStringN: Some(get_string_n),
    propGetDoubleN: Some(get_double_n),
    propGetIntN: Some(get_int_n),
    propReset: Some(reset),
    propGetDimension: Some(get_dimension),
};
